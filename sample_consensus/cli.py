"""`sample-consensus`: design, certify, simulate and run from one entry point.

Bad input anywhere ends with one line on stderr and exit status 2; `certify` exits 1 when the
gain is not certified.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from . import __version__
from .errors import InputError

EXIT_NOT_CERTIFIED = 1
EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line, like every other bad input."""

    def error(self, message):
        raise InputError(message)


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


def cmd_design(args) -> int:
    from .certificate import certify
    from .design import design_gain

    region = _region(args)
    design = design_gain(region)
    certificate = certify(design.gain, design.transform, region)
    payload = {
        "K": design.gain, "T": design.transform, "mu1": design.mu1, "mu2": design.mu2,
        "a": design.bounds.a, "b": design.bounds.b, "c": design.bounds.c, "d": design.bounds.d,
        "k1": design.k1, "k2": design.k2, "method": design.method,
        "inequalities": design.inequalities(),
        **certificate.as_dict(),
        "region": {"hmax": region.hmax, "lambda_min": region.lambda_min, "lambda_max": region.lambda_max},
    }
    _print(payload, args.json)
    return 0


def _transform(args):
    from .design import design_gain

    if args.transform is None:
        return design_gain(_region(args)).transform
    transform = np.array(args.transform, dtype=float).reshape(2, 2)
    if not np.all(np.isfinite(transform)) or abs(np.linalg.det(transform)) < 1e-12 * max(1.0, np.abs(transform).max() ** 2):
        raise InputError(f"--transform: T must be finite and invertible (got {transform.tolist()})")
    return transform


def cmd_certify(args) -> int:
    from .certificate import certify, heatmap
    from .plots import heatmap_figure

    region = _region(args)
    gain = np.array(args.gain, dtype=float)
    if not np.all(np.isfinite(gain)):
        raise InputError(f"--gain: must be finite (got {gain.tolist()})")
    transform = _transform(args)
    certificate = certify(gain, transform, region)
    payload = {"K": gain, "T": transform, **certificate.as_dict()}
    if args.plot:
        hs, lams, values = heatmap(gain, transform, region)
        heatmap_figure(hs, lams, values, args.plot,
                       f"K = [{gain[0]:.4g}, {gain[1]:.4g}], max on grid {values.max():.6f}")
        payload["plot"] = args.plot
    _print(payload, args.json)
    return 0 if certificate.certified else EXIT_NOT_CERTIFIED


def _load(args):
    from .config import load_config

    return load_config(args.config, agents=args.agents, steps=args.steps, seed=args.seed)


def cmd_simulate(args) -> int:
    from tqdm import tqdm

    from .certificate import certify
    from .design import controller
    from .plots import disagreement_figure
    from .simulate import simulate

    config = _load(args)
    if args.runs < 1:
        raise InputError(f"--runs: must be >= 1 (got {args.runs})")
    gain, transform = controller(config.region, config.gain)
    certificate = certify(gain, transform, config.region)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tqdm(total=config.steps, desc="samples", unit="step", disable=None, file=sys.stderr) as bar:
        result = simulate(config, gain, transform, runs=args.runs, save_trajectories=args.save_trajectories,
                          progress=lambda k: bar.update(1))
    disagreement_figure(result.disagreement, gain, out / "disagreement.png")
    lyapunov_ratio = result.lyapunov[:, 1:] / result.lyapunov[:, :-1]
    summary = {
        "config": config.parameters(), "runs": args.runs, "K": gain, "T": transform,
        "certified": certificate.certified, "certified_rate": certificate.certified_rate,
        "final_disagreement": {"max": result.disagreement[:, -1].max(), "median": float(np.median(result.disagreement[:, -1]))},
        "initial_disagreement": {"max": result.disagreement[:, 0].max()},
        "lyapunov_decreased_every_sample": bool((lyapunov_ratio < 1).all()),
        "largest_lyapunov_ratio": lyapunov_ratio.max(),
        "version": __version__,
    }
    (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2))
    if args.save_trajectories:
        np.savez_compressed(out / "trajectories.npz", **result.trajectories())
    print(f"final disagreement (max over {args.runs} runs): {summary['final_disagreement']['max']:.3e}; "
          f"V decreased at every sample: {summary['lyapunov_decreased_every_sample']}; wrote {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sample-consensus", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=__version__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def region_flags(p):
        p.add_argument("--hmax", type=float, required=True, help="longest sampling interval, s")
        p.add_argument("--lambda-min", type=float, required=True, help="smallest nonzero Laplacian eigenvalue")
        p.add_argument("--lambda-max", type=float, required=True, help="largest Laplacian eigenvalue")
        p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("design", help="Algorithm 1's gain for a region, with its certificate")
    region_flags(p)
    p.set_defaults(func=cmd_design)

    p = sub.add_parser("certify", help="check a gain over a region (exit 0 certified, 1 not)")
    p.add_argument("--gain", type=float, nargs=2, metavar=("KP", "KV"), required=True)
    p.add_argument("--transform", type=float, nargs=4, metavar=("T11", "T12", "T21", "T22"),
                   help="the transformation T (default: Algorithm 1's T for the region)")
    p.add_argument("--plot", help="write the sigma_max heatmap to this PNG file")
    region_flags(p)
    p.set_defaults(func=cmd_certify)

    def experiment_flags(p):
        p.add_argument("config", help="ROS 2 parameter file (see config/)")
        p.add_argument("--agents", type=int)
        p.add_argument("--steps", type=int)
        p.add_argument("--seed", type=int)
        p.add_argument("--out", required=True, help="output folder")

    p = sub.add_parser("simulate", help="reference simulation, many Monte Carlo runs")
    experiment_flags(p)
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--save-trajectories", action="store_true")
    p.set_defaults(func=cmd_simulate)
    return parser


def main(argv=None) -> int:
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
