"""
`sample-consensus`: design, certify, simulate and run from one entry point.

Bad input anywhere ends with one line on stderr and exit status 2; `certify` exits 1 when the
gain is not certified.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from . import __version__
from .errors import InputError
from .lockstep import (AGENT_TIMEOUT, LOSS_POLICIES, MIN_SHM_AGENT_TIMEOUT, SUPERVISOR_TIMEOUT,
                       TRANSPORTS, positive_seconds)
from .models import is_double_integrator
from .robots import DEFAULT_ROBOTS

EXIT_NOT_CERTIFIED = 1
EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line, like every other bad input."""

    def error(self, message):
        raise InputError(message)


def _finite(text: str) -> float:
    """Parse a number flag: nan and inf are refused here, before anything starts."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number (got {text[:40]!r})")
    return value


#: Most processes `run` starts on one host (about 70 MB each): more agents go several per process.
MAX_PROCESSES = 100


def _output_folder(path: Path, flag: str) -> Path:
    """Check that ``path`` can be the output folder, before anything is computed or started."""
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag}: {path} exists and is not a folder")
    existing = next(parent for parent in [path, *path.parents] if parent.exists())
    try:  # a real write: permissions alone do not tell (root, read-only mounts, /proc)
        os.rmdir(tempfile.mkdtemp(dir=existing, prefix=".write-check-"))
    except OSError as error:
        raise InputError(f"{flag}: cannot write into {existing}: {error.strerror}") from None
    return path


def _region(args):
    from .design import Region

    return Region(args.hmax, args.lambda_min, args.lambda_max)


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, dict):
        return {key: _jsonable(v) for key, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def _print(payload: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(_jsonable(payload), indent=2))
        return
    for key, value in _jsonable(payload).items():
        print(f"{key:>20}: {value}")


def _gain_label(gain) -> str:
    """'K = [k_1, ..., k_n]' for a figure's title, whatever the model's K."""
    return "K = [" + ", ".join(f"{value:.4g}" for value in np.ravel(gain)) + "]"


def _heatmap(args, region, gain, transform, payload: dict, a=None, b=None) -> None:
    """Write the sigma_max heatmap when --plot is given (matplotlib is imported only then)."""
    if not args.plot:
        return
    from .certificate import heatmap
    from .dynamics import DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B
    from .plots import heatmap_figure

    a = DOUBLE_INTEGRATOR_A if a is None else a
    b = DOUBLE_INTEGRATOR_B if b is None else b
    hs, lams, values = heatmap(gain, transform, region, a=a, b=b)
    heatmap_figure(
        hs, lams, values, args.plot, f"{_gain_label(gain)}, max on grid {values.max():.6f}"
    )
    payload["plot"] = args.plot


def cmd_design(args) -> int:
    from .certificate import certify
    from .design import design_gain
    from .rigorous import prove_contraction

    region = _region(args)
    design = design_gain(region)
    certificate = certify(design.gain, design.transform, region)
    payload = {
        "K": design.gain,
        "T": design.transform,
        "mu1": design.mu1,
        "mu2": design.mu2,
        "a": design.bounds.a,
        "b": design.bounds.b,
        "c": design.bounds.c,
        "d": design.bounds.d,
        "k1": design.k1,
        "k2": design.k2,
        "method": design.method,
        "inequalities": design.inequalities(),
        **certificate.as_dict(),
        "rigorous": prove_contraction(design.gain, design.transform, region).certified,
        "region": {
            "hmax": region.hmax,
            "lambda_min": region.lambda_min,
            "lambda_max": region.lambda_max,
        },
    }
    _heatmap(args, region, design.gain, design.transform, payload)
    _print(payload, args.json)
    return 0


def _transform(args, n: int = 2):
    from .design import design_gain

    if args.transform is None:
        return design_gain(_region(args)).transform
    if len(args.transform) != n * n:
        raise InputError(f"--transform: needs n x n = {n * n} values (got {len(args.transform)})")
    transform = np.array(args.transform, dtype=float).reshape(n, n)
    if not np.all(np.isfinite(transform)) or abs(np.linalg.det(transform)) < 1e-12 * max(
        1.0, np.abs(transform).max() ** 2
    ):
        raise InputError(
            f"--transform: T must be finite and invertible (got {transform.tolist()})"
        )
    return transform


def _system(args):
    """Return (A, B) from --model and its parameters, or --A/--B for a custom model."""
    from .models import check_system, model_matrices

    if args.A is not None or args.B is not None:
        if args.A is None or args.B is None:
            raise InputError("--A and --B go together")
        n = int(round(len(args.A) ** 0.5))
        if n * n != len(args.A) or len(args.B) % n:
            raise InputError(
                f"--A needs n x n values and --B n x m (got {len(args.A)} and {len(args.B)})"
            )
        return check_system(np.array(args.A).reshape(n, n), np.array(args.B).reshape(n, -1))
    return model_matrices(args.model, args.damping, args.time_constant)


def cmd_certify(args) -> int:
    from .certificate import certify
    from .delay import certify_gain, largest_input_delay

    if args.config:
        region, delay_region, a, b, gain, transform, certificate = _controller_of_config(args)
    else:
        missing = [
            flag
            for flag, value in (
                ("--gain", args.gain),
                ("--hmax", args.hmax),
                ("--lambda-min", args.lambda_min),
                ("--lambda-max", args.lambda_max),
            )
            if value is None
        ]
        if missing:
            raise InputError(f"{', '.join(missing)}: needed (or --config FILE)")
        region = _region(args)
        delay_region = _delay_region(args, region)
        a, b = _system(args)
        n, m = b.shape
        certificate = None
        gain = np.array(args.gain, dtype=float)
        if not np.all(np.isfinite(gain)) or gain.size != m * n:
            raise InputError(
                f"--gain: needs m x n = {m} x {n} finite values, row by row (got {gain.tolist()})"
            )
        gain = gain.reshape(m, n)
        if delay_region.delayed or args.max_input_delay:
            transform = None if args.transform is None else _transform(args, n + m)
        elif args.transform is None and n != 2:
            raise InputError(f"--transform: needed for this model (n x n = {n * n} values)")
        else:
            transform = _transform(args, n)
    payload = {"K": gain, "A": a, "B": b}
    if args.max_input_delay:
        if args.input_delay is not None or args.transform is not None or args.plot:
            raise InputError("--max-input-delay: searches the delay bound and T; drop "
                             "--input-delay, --transform and --plot")
        h_min = args.h_min if not args.config else (delay_region.h_min or None)
        payload["max_input_delay"], transform, certificate = largest_input_delay(
            gain, region, h_min, a, b)
        if certificate is None:
            payload.update(certified=False, reason="not certified for any input delay tried")
            _print(payload, args.json)
            return EXIT_NOT_CERTIFIED
    elif delay_region.delayed:
        if args.plot:
            raise InputError("--plot: the heatmap is of the system without delay")
        if certificate is None:   # a config's controller comes with its certificate
            transform, certificate = certify_gain(gain, delay_region, a, b, transform)
    else:
        certificate = certify(gain, transform, region, a, b, h_min=delay_region.h_min)
    payload.update(T=transform, **certificate.as_dict())
    if certificate.input_delay > 0:
        payload["checked"] = (
            "lambda exactly (M is affine in lambda: its two endpoints); (h, tau) sampled at "
            f"{certificate.grid_points} points refined around the peaks, not proven between them"
        )
    elif is_double_integrator(a, b) and certificate.h_min == 0:
        payload["rigorous"] = _proof(gain, transform, region)
    if certificate.input_delay == 0:
        _heatmap(args, region, gain, transform, payload, a, b)
    _print(payload, args.json)
    return 0 if certificate.certified else EXIT_NOT_CERTIFIED


def _delay_region(args, region):
    """--input-delay and --h-min (h_min = the delay bound unless given) around the region."""
    from .delay import DelayRegion

    tau = 0.0 if args.input_delay is None else args.input_delay
    if args.h_min is None and tau >= region.hmax:   # refused in its own name, not as h_min's
        raise InputError(f"--input-delay: must be < hmax = {region.hmax} s (got {tau})")
    return DelayRegion(region, tau, tau if args.h_min is None else args.h_min)


def _controller_of_config(args):
    """
    Return (region, delay region, A, B, K, T, certificate) of --config.

    The file stands alone: no flags of its own. The certificate comes only with a delay (the
    SDP that finds T checks it); None otherwise.
    """
    from .config import load_config
    from .controller import resolve_controller
    from .delay import DelayRegion

    given = [
        flag
        for flag, value in (
            ("--gain", args.gain),
            ("--transform", args.transform),
            ("--hmax", args.hmax),
            ("--lambda-min", args.lambda_min),
            ("--lambda-max", args.lambda_max),
            ("--A", args.A),
            ("--B", args.B),
            ("--input-delay", args.input_delay),
            ("--h-min", args.h_min),
        )
        if value is not None
    ]
    if given or args.model != "double_integrator":
        raise InputError(
            "--config: the file gives the model, region, delay, K and T; drop "
            f"{', '.join(given) or '--model'}"
        )
    config = load_config(args.config)
    certificate = None
    if config.delayed:
        from .controller import delayed_controller

        a, b, gain, transform, certificate = delayed_controller(config)
    else:
        a, b, gain, transform = resolve_controller(config, synthesize_missing=False)
    return config.region, DelayRegion.of(config), a, b, gain, transform, certificate


def _proof(gain, transform, region) -> dict:
    """Run the exact check of rigorous.py, as reported by certify and synthesize."""
    from .rigorous import prove_contraction

    proof = prove_contraction(gain, transform, region)
    return {"certified": proof.certified, "failures": [list(f) for f in proof.failures]}


def cmd_synthesize(args) -> int:
    from .certificate import certify
    from .design import design_gain
    from .synthesis import synthesize

    region = _region(args)
    delay_region = _delay_region(args, region)
    a, b = _system(args)
    if delay_region.delayed:
        return _synthesize_delayed(args, delay_region, a, b)
    # refused before solving
    compare = _comparison_config(args.compare, region) if args.compare else None
    result = synthesize(region, a, b, h_min=delay_region.h_min)
    payload = {
        "K": result.gain,
        "T": result.transform,
        "certified_rate": result.verification.certified_rate,
        "sdp_rate": result.design_rate,
        "margin": result.margin,
        "certified": result.verification.certified,
        "sdp_grid_points": result.grid_points,
        "verification_grid_points": result.verification.grid_points,
        "sigma_max_at_hmax": result.verification.sigma_max_at_hmax,
    }
    if is_double_integrator(a, b):
        payload["rigorous"] = _proof(result.gain, result.transform, region)
        paper = design_gain(region)
        paper_rate = certify(
            paper.gain, paper.transform, region, h_min=delay_region.h_min).certified_rate
        payload["paper_design"] = {"K": paper.gain, "certified_rate": paper_rate,
                                   "ratio": result.verification.certified_rate / paper_rate}
    if compare is not None:
        payload["comparison"] = _compare_on_schedules(args, compare, result)
    _print(payload, args.json)
    return 0 if result.verification.certified else EXIT_NOT_CERTIFIED


def _synthesize_delayed(args, delay_region, a, b) -> int:
    """Synthesis for a region with an input delay (delay.py), against the paper's gain."""
    from .delay import certify_gain, synthesize_delayed
    from .design import design_gain

    if args.compare or args.plot:
        raise InputError("--compare, --plot: for the system without delay")
    result = synthesize_delayed(delay_region, a, b)
    payload = {
        "K": result.gain,
        "T": result.transform,
        "sdp_rate": result.design_rate,
        **result.verification.as_dict(),
    }
    if is_double_integrator(a, b):
        paper = design_gain(delay_region.region)
        _, paper_certificate = certify_gain(paper.gain, delay_region)
        payload["paper_design"] = {"K": paper.gain, "certified": paper_certificate.certified,
                                   "certified_rate": paper_certificate.certified_rate}
    _print(payload, args.json)
    return 0 if result.verification.certified else EXIT_NOT_CERTIFIED


def _comparison_config(path: str, region):
    """Load the config of --compare, which must be for the region synthesised."""
    from .config import load_config

    config = load_config(path)
    if config.region != region:
        raise InputError(f"--compare: {path} is for another region than the flags")
    return config


def _compare_on_schedules(args, config, result) -> dict:
    """Simulate the paper's design and the synthesised gain on the same schedules; draw both."""
    from .design import design_gain
    from .plots import comparison_figure
    from .simulate import simulate

    paper = design_gain(config.region)
    runs = {}
    for name, gain, transform in (("paper", paper.gain, paper.transform),
                                  ("synthesised", result.gain[0], result.transform)):
        runs[name] = simulate(config, gain, transform, runs=args.runs)
    out = {}
    for name, run in runs.items():
        below = run.disagreement < 1e-3
        first = np.where(below.any(axis=1), below.argmax(axis=1), -1)
        t = run.sample_times
        reached = first >= 0
        out[name] = {
            "median_final_disagreement": float(np.median(run.disagreement[:, -1])),
            "runs_below_1e-3": int(reached.sum()),
            "median_time_to_1e-3_s": (
                float(np.median(t[reached, first[reached]])) if reached.any() else None
            ),
        }
    if args.plot:
        comparison_figure(
            {k: (v.disagreement, v.sample_times) for k, v in runs.items()},
            args.plot,
            f"{args.runs} runs of {Path(args.compare).name}, same schedules",
        )
        out["plot"] = args.plot
    return out


def _load(args):
    from .config import load_config

    return load_config(args.config, agents=args.agents, steps=args.steps, seed=args.seed)


def cmd_simulate(args) -> int:
    from tqdm import tqdm

    from .certificate import certify
    from .controller import delayed_controller, resolve_controller
    from .plots import disagreement_figure, lyapunov_figure
    from .simulate import decreased_every_sample, simulate, simulate_linear

    config = _load(args)
    if args.runs < 1:
        raise InputError(f"--runs: must be >= 1 (got {args.runs})")
    if config.delayed:
        a, b, gain, transform, certificate = delayed_controller(config)
    else:
        a, b, gain, transform = resolve_controller(config)
        certificate = certify(gain, transform, config.region, a, b, h_min=config.h_min)
    out = _output_folder(Path(args.out), "--out")
    if args.save_trajectories:
        from .config import MAX_TRAJECTORY_VALUES

        values = args.runs * (config.steps + 1) * config.agents * config.dimensions
        if values > MAX_TRAJECTORY_VALUES:
            raise InputError(
                f"--save-trajectories: {args.runs} runs would hold {values:.3g} positions, more "
                f"than {MAX_TRAJECTORY_VALUES:.0e}; fewer runs, or no saved trajectories"
            )
    out.mkdir(parents=True, exist_ok=True)
    if config.double_integrator and not config.delayed:
        with tqdm(
            total=config.steps, desc="samples", unit="step", disable=None, file=sys.stderr
        ) as bar:
            result = simulate(
                config,
                gain[0],
                transform,
                runs=args.runs,
                save_trajectories=args.save_trajectories,
                progress=lambda k: bar.update(1),
            )
    else:
        result = simulate_linear(
            config, a, b, gain, transform, runs=args.runs, save_trajectories=args.save_trajectories
        )
    disagreement_figure(result.disagreement, np.ravel(gain), out / "disagreement.png")
    t = result.sample_times
    lyapunov_figure(result.lyapunov, t, certificate.certified_rate, out / "lyapunov.png")
    # over the steps that end above V's rounding floor, as the check judges them
    judged = result.lyapunov[:, 1:] > result.lyapunov_floor[:, 1:]
    lyapunov_ratio = (result.lyapunov[:, 1:] / result.lyapunov[:, :-1])[judged]
    bound = result.lyapunov[:, :1] * np.exp(-certificate.certified_rate * t) * (1 + 1e-9)
    bound_held = bool(np.all(result.lyapunov <= np.maximum(bound, result.lyapunov_floor)))
    summary = {
        "config": config.parameters(),
        "runs": args.runs,
        "K": gain,
        "T": transform,
        "A": a,
        "B": b,
        "certified": certificate.certified,
        "certified_rate": certificate.certified_rate,
        "certificate": certificate.as_dict(),
        "final_disagreement": {
            "max": result.disagreement[:, -1].max(),
            "median": float(np.median(result.disagreement[:, -1])),
        },
        "initial_disagreement": {"max": result.disagreement[:, 0].max()},
        "lyapunov_decreased_every_sample": decreased_every_sample(
            result.lyapunov, result.lyapunov_floor),
        "largest_lyapunov_ratio": lyapunov_ratio.max() if lyapunov_ratio.size else None,
        "rate_bound_held": bound_held,
        "version": __version__,
    }
    (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2))
    if args.save_trajectories:
        np.savez_compressed(out / "trajectories.npz", **result.trajectories())
    print(
        f"final disagreement (max over {args.runs} runs): "
        f"{summary['final_disagreement']['max']:.3e}; "
        f"V decreased at every sample: {summary['lyapunov_decreased_every_sample']}; "
        f"V <= V0 exp(-{certificate.certified_rate:.4g} t): {bound_held}; wrote {out}"
    )
    return 0


def _agents_here(args, config) -> tuple[list[int], bool]:
    """Return the agents this host runs, and whether it runs the supervisor (one host does)."""
    from .config import parse_agent_ids

    if args.only_agents and args.skip_agents:
        raise InputError("--only-agents and --skip-agents: give one of them")
    if args.only_agents:
        return sorted(parse_agent_ids(args.only_agents, "--only-agents", config.agents)), False
    if args.skip_agents:
        skipped = set(parse_agent_ids(args.skip_agents, "--skip-agents", config.agents))
        return [i for i in range(config.agents) if i not in skipped], True
    return list(range(config.agents)), True


def _robots(args) -> tuple:
    """Return the kinds of simulated robots `run --plant simulated --robots ...` asks for."""
    from .errors import brief
    from .robots import ROBOT_KINDS

    if args.plant == "internal":
        if args.robots is not None:
            raise InputError("--robots: only with --plant simulated (the agents drive no robot)")
        return ()
    kinds = tuple(args.robots.split(",")) if args.robots else DEFAULT_ROBOTS
    unknown = [kind for kind in kinds if kind not in ROBOT_KINDS]
    if unknown:
        raise InputError(f"--robots: kinds of {', '.join(ROBOT_KINDS)} (got {brief(unknown)})")
    return kinds


def _certified_delay(config):
    """
    Refuse a robot team whose delay bound the gain does not certify; else the config with T.

    The T found is written into the config the processes get, so that the supervisor checks it
    instead of searching it again.
    """
    from .controller import delayed_controller

    *_, gain, transform, certificate = delayed_controller(config)
    if not certificate.certified:
        raise InputError(
            f"input_delay: gain {gain.tolist()} is not certified for delays up to "
            f"{config.delay_bounds[1]} s with h_min {config.h_min} s; refusing to run "
            f"(`certify --config FILE --max-input-delay` finds the largest bound)")
    return config.replace(transform=[float(v) for v in transform.ravel()])


def cmd_run(args) -> int:
    from tqdm import tqdm

    from .certificate import certify
    from .controller import agent_law
    from .launch import RunOptions, check_domain_id, run

    config = _load(args)
    robots = _robots(args)
    law, transform = agent_law(config, on_robots=bool(robots))
    if config.delayed:
        config = _certified_delay(config)
    elif not certify(law.gain, transform, config.region, law.a, law.b).certified:
        raise InputError(
            f"gain {law.gain.tolist()} is not certified for the region; refusing to run"
        )
    config.topologies_from_file()  # a bad topology file is refused before any process starts
    if args.time_scale < 0:
        raise InputError(f"--time-scale: must be >= 0 (got {args.time_scale})")
    positive_seconds("--agent-timeout", args.agent_timeout)
    positive_seconds("--supervisor-timeout", args.supervisor_timeout)
    if args.transport == "shm" and args.agent_timeout < MIN_SHM_AGENT_TIMEOUT:
        raise InputError(
            f"--agent-timeout: at least {MIN_SHM_AGENT_TIMEOUT} s over shared memory (got "
            f"{args.agent_timeout}): a killed process can stall the others' writers for 1 s; "
            "use the default --transport udp for less"
        )
    if robots:
        args.paced = True   # robots live in real time
        if args.agents_per_process != 1 or args.namespace:
            raise InputError("--plant simulated: one agent per process, each with its robot in "
                             "/robot_<i> (no --agents-per-process or --namespace)")
    agent_ids, supervisor_here = _agents_here(args, config)
    if (args.only_agents or args.skip_agents) and args.domain_id is None:
        raise InputError("--domain-id: every host of a run must use the same one; give it")
    check_domain_id(args.domain_id, "--domain-id")
    per_process = max(1, args.agents_per_process)
    processes = -(-len(agent_ids) // per_process) + supervisor_here + bool(args.record)
    if processes > MAX_PROCESSES:
        raise InputError(
            f"--agents-per-process: {len(agent_ids)} agents, {per_process} per process, make "
            f"{processes} processes (about {processes * 70 / 1024:.1f} GiB); at most "
            f"{MAX_PROCESSES}: host more agents per process"
        )
    out = _output_folder(Path(args.out or Path("runs") / Path(args.config).stem), "--out")
    if args.record:
        _output_folder(Path(args.record), "--record")
    options = RunOptions(
        out=out,
        agents_per_process=args.agents_per_process,
        paced=args.paced,
        time_scale=args.time_scale,
        domain_id=args.domain_id,
        discovery_range=args.discovery_range,
        record=Path(args.record) if args.record else None,
        on_agent_loss=args.on_agent_loss,
        agent_timeout=args.agent_timeout,
        supervisor_timeout=args.supervisor_timeout,
        agent_ids=agent_ids,
        supervisor=supervisor_here,
        static_peers=args.static_peers,
        transport=args.transport,
        namespace=args.namespace,
        robots=robots,
    )
    with tqdm(
        total=config.steps, desc="samples", unit="sample", disable=None, file=sys.stderr
    ) as bar:
        def progress(record):
            bar.n = record["progress"]
            bar.set_postfix(
                disagreement=f"{record['disagreement']:.3e}",
                V=f"{record['lyapunov']:.3e}",
                refresh=False,
            )
            bar.refresh()

        options.progress = progress
        try:
            summary = run(config, options)
        except RuntimeError as error:
            bar.close()
            print(f"sample-consensus: run failed: {error}", file=sys.stderr)
            return 1
    for event in summary.get("events", []):
        print(
            f"sample {event['sample']}: {event['event']}: "
            + ", ".join(f"{k}={v}" for k, v in event.items() if k not in ("sample", "event")),
            file=sys.stderr,
        )
    if not supervisor_here:
        print(
            f"agents {', '.join(map(str, agent_ids))} finished; the supervisor's host has the "
            f"report; wrote {out}"
        )
        return 0
    print(
        f"{summary['samples']} samples in {summary['wall_time_s']:.2f} s "
        f"({summary['samples_per_second']:.0f}/s) "
        f"over {summary['launcher']['processes']} processes; final disagreement "
        f"{summary['final_disagreement']:.3e}; "
        f"V decreased at every sample: {summary['lyapunov_decreased_every_sample']}; wrote {out}"
    )
    if "timing" in summary:
        print(timing_line(summary["timing"]))
    return 0


def timing_line(timing: dict) -> str:
    """One line of a run's robot timing (summary or bag), in ms."""
    def ms(spread):
        return "/".join("-" if v is None else f"{v * 1e3:.1f}" for v in spread.values())

    return (f"robots: command delay p50/p99/max {ms(timing['command_delay_s'])} ms, sampling "
            f"jitter {ms(timing['sampling_jitter_s'])} ms, over {timing['records']} samples; "
            f"certified input delay {timing['certified_input_delay_s'] * 1e3:.0f} ms (within: "
            f"{timing['delay_within_certificate']}), intervals within [h_min, hmax): "
            f"{timing['intervals_within_region']}")


def cmd_analyze(args) -> int:
    from .analysis import analyze

    report = analyze(args.bag)
    if args.json:
        print(json.dumps(_jsonable(report), indent=2))
    else:
        summary = {
            key: value for key, value in report.items() if key not in ("disagreement", "lyapunov")
        }
        _print(summary, False)
        if "timing" in report:
            print(timing_line(report["timing"]))
    healthy = (
        report["lyapunov_decreased_every_sample"]
        and not report["samples_with_missing_states"]
        and not report["missing_sample_indices"]
    )
    return 0 if healthy else 1


def cmd_plot(args) -> int:
    from .analysis import read_run
    from .plots import recorded_run_figure

    run = read_run(args.bag)
    stamps, state, complete, d, v = run.per_sample()
    recorded_run_figure(
        stamps[complete],
        state[complete][..., 0],
        d[complete],
        v[complete],
        args.out,
        f"{Path(args.bag).name}: {run.config.agents} agents, seed {run.config.seed}, "
        + _gain_label(run.gain),
    )
    print(f"wrote {args.out}")
    return 0


def cmd_topics(args) -> int:
    from .inspect_tools import list_topics

    return list_topics(args.wait)


def cmd_echo(args) -> int:
    from .inspect_tools import echo

    return echo(args.topic, args.count, args.wait, None if args.full else 32)


def cmd_watch(args) -> int:
    from .inspect_tools import watch

    return watch(args.duration, args.interval, args.plain)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sample-consensus", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=__version__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def region_flags(p, required=True):
        p.add_argument(
            "--hmax", type=_finite, required=required, help="longest sampling interval, s"
        )
        p.add_argument(
            "--lambda-min",
            type=_finite,
            required=required,
            help="smallest nonzero Laplacian eigenvalue",
        )
        p.add_argument(
            "--lambda-max", type=_finite, required=required, help="largest Laplacian eigenvalue"
        )
        p.add_argument("--json", action="store_true", help="print JSON")
        p.add_argument(
            "--plot", help="write the sigma_max heatmap over the region to this PNG file"
        )

    def delay_flags(p):
        p.add_argument("--input-delay", type=_finite, metavar="TAU_MAX",
                       help="s, the longest delay before u_k acts (beyond the paper)")
        p.add_argument("--h-min", type=_finite,
                       help="s, the shortest sampling interval (default: the delay bound)")

    p = sub.add_parser("design", help="Algorithm 1's gain for a region, with its certificate")
    region_flags(p)
    p.set_defaults(func=cmd_design)

    def model_flags(p):
        from .models import MODELS

        p.add_argument(
            "--model", choices=[m for m in MODELS if m != "custom"], default="double_integrator"
        )
        number = dict(type=_finite)
        p.add_argument("--damping", **number, default=0.5, help="1/s, damped_double_integrator")
        p.add_argument("--time-constant", **number, default=0.5, help="s, vehicle actuator lag")
        p.add_argument("--A", **number, nargs="+", help="a custom model's A, row by row (n x n)")
        p.add_argument("--B", **number, nargs="+", help="a custom model's B, row by row (n x m)")

    p = sub.add_parser("certify", help="check a gain over a region (exit 0 certified, 1 not)")
    p.add_argument(
        "--gain",
        type=_finite,
        nargs="+",
        metavar="K",
        help="K row by row (the double integrator: KP KV)",
    )
    p.add_argument(
        "--transform",
        type=_finite,
        nargs="+",
        metavar="T",
        help="T row by row (default for the double integrator: Algorithm 1's T for the region)",
    )
    p.add_argument(
        "--config",
        help="a run's parameter file instead of the flags: its model, region, K and T "
        "(Algorithm 1's for a double integrator without a gain), as `run` would use them",
    )
    region_flags(p, required=False)
    model_flags(p)
    delay_flags(p)
    p.add_argument("--max-input-delay", action="store_true",
                   help="the largest delay bound certified for the gain (bisection)")
    p.set_defaults(func=cmd_certify)

    p = sub.add_parser(
        "synthesize", help="K and T maximising the certified rate (an SDP), verified densely"
    )
    region_flags(p)
    model_flags(p)
    delay_flags(p)
    p.add_argument(
        "--compare",
        metavar="CONFIG",
        help="simulate the paper's design and the result on this config's schedules",
    )
    p.add_argument("--runs", type=int, default=20, help="runs for --compare")
    p.set_defaults(func=cmd_synthesize)

    def experiment_flags(p, out_required=True):
        p.add_argument("config", help="ROS 2 parameter file (see config/)")
        p.add_argument("--agents", type=int)
        p.add_argument("--steps", type=int)
        p.add_argument("--seed", type=int)
        p.add_argument("--out", required=out_required, help="output folder")

    p = sub.add_parser("simulate", help="reference simulation, many Monte Carlo runs")
    experiment_flags(p)
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--save-trajectories", action="store_true")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("run", help="the distributed system: a supervisor and agent processes")
    experiment_flags(p, out_required=False)
    p.add_argument("--agents-per-process", type=int, default=1)
    p.add_argument(
        "--paced", action="store_true", help="wait h_k * time-scale of wall time between samples"
    )
    p.add_argument("--time-scale", type=_finite, default=1.0)
    p.add_argument(
        "--domain-id", type=int, help="ROS_DOMAIN_ID (default: a random one of the run's own)"
    )
    p.add_argument(
        "--discovery-range",
        default="LOCALHOST",
        choices=["LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF"],
        help="ROS_AUTOMATIC_DISCOVERY_RANGE for the run's processes",
    )
    p.add_argument(
        "--record", metavar="BAG", help="also record every topic into this rosbag2 (MCAP) folder"
    )
    p.add_argument(
        "--on-agent-loss",
        choices=LOSS_POLICIES,
        default=LOSS_POLICIES[0],
        help="a lost agent aborts the run (default), or leaves the team and the rest go on",
    )
    p.add_argument("--agent-timeout", type=_finite, default=AGENT_TIMEOUT,
                   help=f"s without an agent's state before it is lost (default {AGENT_TIMEOUT})")
    p.add_argument("--supervisor-timeout", type=_finite, default=SUPERVISOR_TIMEOUT,
                   help="s without a message from the supervisor before the agents hold zero "
                        f"input and stop (default {SUPERVISOR_TIMEOUT})")
    p.add_argument(
        "--only-agents",
        metavar="IDS",
        help="this host runs only these agents (another runs the supervisor)",
    )
    p.add_argument(
        "--skip-agents",
        metavar="IDS",
        help="this host runs the supervisor and all agents but these",
    )
    p.add_argument(
        "--static-peers",
        metavar="ADDRESSES",
        help="ROS_STATIC_PEERS, ';'-separated: the other hosts",
    )
    p.add_argument("--transport", choices=TRANSPORTS, default=TRANSPORTS[0],
                   help="udp: every message over the network stack, none through shared memory "
                        "(a killed process cannot stall the others); shm: Fast DDS's shared "
                        "memory on one host"),
    p.add_argument(
        "--namespace",
        metavar="PATTERN",
        help="each agent process in its own namespace, e.g. robot_{i} ({i}: its first agent)",
    )
    p.add_argument("--plant", choices=["internal", "simulated"], default="internal",
                   help="simulated: each agent drives a simulated robot (odom in, commands out) "
                        "in /robot_<i>, in real time")
    p.add_argument("--robots", metavar="KINDS",
                   help="with --plant simulated, the robots cycled over the agents: accel "
                        "(AccelStamped), velocity (TwistStamped), unicycle (hand point); "
                        f"default {','.join(DEFAULT_ROBOTS)}")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "analyze",
        help="rebuild a recorded run from its bag (exit 1 if V ever grew or data is missing)",
    )
    p.add_argument("bag", help="rosbag2 folder written by `run --record` or the recorder node")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("plot", help="disagreement, V and positions of a recorded run")
    p.add_argument("bag")
    p.add_argument("--out", required=True, help="PNG file")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("topics", help="list topics with types and publisher and subscriber counts")
    p.add_argument("--wait", type=_finite, default=3.0, help="longest time given to discovery, s")
    p.set_defaults(func=cmd_topics)

    p = sub.add_parser("echo", help="print a topic's messages as YAML")
    p.add_argument("topic")
    p.add_argument("--count", type=int, help="stop after this many messages")
    p.add_argument(
        "--wait", type=_finite, default=5.0, help="longest time to wait for a publisher, s"
    )
    p.add_argument(
        "--full", action="store_true", help="print long arrays whole (default: first 32 items)"
    )
    p.set_defaults(func=cmd_echo)

    p = sub.add_parser("watch", help="live view of a running system")
    p.add_argument(
        "--duration",
        type=_finite,
        help="stop after this many seconds (default: at the end of the run)",
    )
    p.add_argument("--interval", type=_finite, default=0.5, help="seconds between frames")
    p.add_argument(
        "--plain", action="store_true", help="append frames instead of redrawing the screen"
    )
    p.set_defaults(func=cmd_watch)
    return parser


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    import signal

    # A terminated or interrupted launcher still ends its children; SIGINT is set too because a
    # background job of a non-interactive shell inherits it ignored (Ctrl-C by PID did nothing).
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    from .blas import one_blas_thread
    one_blas_thread()
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except InputError as error:
        print(f"sample-consensus: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("sample-consensus: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
