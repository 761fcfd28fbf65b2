"""
Agent-steps per second: the vectorised simulator against a plain per-agent loop, same run.

    python benchmarks/simulator_speed.py [--runs 100] [--agents 100] [--steps 1000]

The vectorised figure is Example 2 at full scale, topology generation included, timed end to
end. The baseline is the plain per-agent Python loop (floats, a sum over neighbours per agent and
axis, the core's exact step) on a slice of the same work; both are printed as agent-steps per
second, measured in the same process.
"""

import argparse
import time

from sample_consensus.config import load_config
from sample_consensus.design import controller
from sample_consensus.dynamics import seconds, step_double_integrator
from sample_consensus.schedule import draw_schedule, initial_state
from sample_consensus.simulate import simulate

from examples import EXAMPLE_2


def per_agent_loop(config, gain, runs):
    """Plain Python: every agent sums over its neighbours in floats, then steps its own axes."""
    kp, kv = float(gain[0]), float(gain[1])
    n, dims = config.agents, config.dimensions
    for run in range(runs):
        schedule = draw_schedule(config, run)
        position, velocity = (a.tolist() for a in initial_state(config, run))
        for k, h in enumerate(seconds(schedule.h_ns).tolist()):
            w = schedule.weights[schedule.topology_index[k]].tolist()
            new_p, new_v = [], []
            for i in range(n):
                p_i, v_i = [], []
                for axis in range(dims):
                    u = 0.0
                    for j in range(n):
                        if w[i][j]:
                            u += w[i][j] * (kp * (position[j][axis] - position[i][axis])
                                            + kv * (velocity[j][axis] - velocity[i][axis]))
                    p, v = step_double_integrator(position[i][axis], velocity[i][axis], u, h)
                    p_i.append(p)
                    v_i.append(v)
                new_p.append(p_i)
                new_v.append(v_i)
            position, velocity = new_p, new_v


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--agents", type=int, default=100)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--loop-runs", type=int, default=1)
    parser.add_argument("--loop-steps", type=int, default=100)
    args = parser.parse_args()

    config = load_config(EXAMPLE_2, agents=args.agents, steps=args.steps)
    gain, transform = controller(config.region)

    start = time.perf_counter()
    simulate(config, gain, transform, runs=args.runs)
    vectorised_s = time.perf_counter() - start
    vectorised_rate = args.runs * args.agents * args.steps / vectorised_s

    loop_config = config.replace(steps=args.loop_steps)
    start = time.perf_counter()
    per_agent_loop(loop_config, gain, args.loop_runs)
    loop_s = time.perf_counter() - start
    loop_rate = args.loop_runs * args.agents * args.loop_steps / loop_s

    print(
        f"vectorised: {args.runs} runs x {args.agents} agents x {args.steps} samples in "
        f"{vectorised_s:.2f} s "
        f"= {vectorised_rate:,.0f} agent-steps/s (target: under 2 s at 100 x 100 x 1000)"
    )
    print(
        f"per-agent loop: {args.loop_runs} run x {args.agents} agents x {args.loop_steps} "
        f"samples in {loop_s:.2f} s "
        f"= {loop_rate:,.0f} agent-steps/s"
    )
    print(f"ratio vectorised / loop: {vectorised_rate / loop_rate:.0f}x (target: >= 50x)")


if __name__ == "__main__":
    main()
