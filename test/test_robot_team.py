"""Agents on simulated robots (plant: external), in process: consensus, timing and safety."""

import bisect
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
import yaml
from geometry_msgs.msg import AccelStamped, TwistStamped
from nav_msgs.msg import Odometry
from builtin_interfaces.msg import Time
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from sample_consensus.agent import host_agents
from sample_consensus.analysis import analyze
from sample_consensus.config import from_mapping
from sample_consensus.design import controller
from sample_consensus.dynamics import step_double_integrator
from sample_consensus.plant import PlantNode
from sample_consensus.protocol import experiment_overrides
from sample_consensus.robots import hand_point
from sample_consensus.schedule import draw_schedule, initial_state
from sample_consensus.simulate import simulate
from sample_consensus.spin import Spinner
from sample_consensus.supervisor import SupervisorNode
from sample_consensus.topology import laplacian

pytestmark = pytest.mark.processes

RATE = 200.0       # Hz, the plants' integration
OFFSET = 0.2       # m, the unicycles' hand point
#: s, the oldest odometry an agent samples. The tests are about the law, not this default
#: (0.5 s): one Python thread carries the whole team here and falls that far behind on a loaded
#: machine. The bounds below integrate over this window.
STATE_TIMEOUT = 2.0


#: Four robots at rest, 2 m apart at most.
TEAM = dict(agents=4, dimensions=2, hmax=0.4, lambda_min=0.5, lambda_max=4.0, switch_every=10,
            steps=30, seed=2, initial_position_spread=2.0, initial_velocity_spread=0.0)


def team_config(**overrides):
    return from_mapping({**TEAM, **overrides})


def run_team(config, drive="double_integrator", command="accel", timeout=40.0, agent=(),
             plant=(), guests=None, until=None, every=(), watch_plants=None,
             silence_supervisor=False):
    """
    Run a paced supervisor, one plant and one external agent per robot in ``/robot_<i>``.

    The robots start at rest where the config puts the agents (a unicycle's hand point there,
    heading 0). ``every`` are parameters of every node; ``watch_plants(plants)`` runs before the
    spin. ``until(supervisor)`` ends the run early. The agents are destroyed first (as
    when a process ends) and the rest spun 0.5 s more, so their last word reaches the robots.
    With ``silence_supervisor`` the supervisor goes at ``until`` instead, and the rest spins on
    until every agent has finished (by itself). Returns (supervisor, plants, agent nodes).
    """
    context = rclpy.Context()
    rclpy.init(context=context)
    nodes, plants, agents, team = [], [], [], []
    try:
        overrides = experiment_overrides(config)
        supervisor = SupervisorNode(context=context, parameter_overrides=[
            *overrides, Parameter("paced", value=True), *every])
        nodes.append(supervisor)
        position, _ = initial_state(config)
        for i in range(config.agents):
            axle = hand_point(position[i], 0.0, -OFFSET if drive == "unicycle" else 0.0)
            plants.append(PlantNode(context=context, namespace=f"/robot_{i}", parameter_overrides=[
                Parameter("drive", value=drive), Parameter("command", value=command),
                Parameter("rate", value=RATE),
                Parameter("initial_pose", value=[float(axle[0]), float(axle[1]), 0.0]), *plant,
                *every]))
            host, nodes_of_agent = host_agents([i], context, [
                *overrides, Parameter("plant", value="external"), Parameter("drive", value=drive),
                Parameter("command", value=command), Parameter("hand_offset", value=OFFSET),
                Parameter("state_timeout", value=STATE_TIMEOUT), *agent, *every],
                namespace=f"/robot_{i}")
            agents += nodes_of_agent
            team += [host, *nodes_of_agent]
            nodes += [plants[-1]]
        if guests is not None:
            nodes += guests(context)
        if watch_plants is not None:
            watch_plants(plants)
        deadline = time.monotonic() + timeout
        # one executor throughout: a new one would not see what the last left queued
        with Spinner(context, [*nodes, *team]) as spinner:
            spinner.run(lambda: (until or (lambda s: s.done))(supervisor)
                        or time.monotonic() > deadline)
            assert time.monotonic() < deadline, f"the robot team did not end within {timeout} s"
            if silence_supervisor:
                spinner.remove(supervisor)
                nodes.remove(supervisor)
                supervisor.destroy_node()
                spinner.run(lambda: all(a.finished for a in agents)
                            or time.monotonic() > deadline)
                assert time.monotonic() < deadline, f"the agents did not end within {timeout} s"
            for node in team:
                spinner.remove(node)
                node.destroy_node()
            team = []
            end = time.monotonic() + 0.5
            spinner.run(lambda: time.monotonic() > end)
        return supervisor, plants, agents
    finally:
        for node in [*nodes, *team]:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def path_of(plant) -> list:
    """
    Log a double-integrator plant's exact path: (ns, position, velocity, acceleration) per step.

    Each entry is the state at the end of a step and the acceleration it was integrated under;
    the first is the start, at rest.
    """
    robot = plant.robot
    path = [(plant.last_ns, robot.position.copy(), robot.velocity.copy(), np.zeros(3))]
    step = robot.step

    def logged(dt, acceleration=None, velocity=None):
        step(dt, acceleration=acceleration, velocity=velocity)
        path.append((plant.last_ns, robot.position.copy(), robot.velocity.copy(),
                     np.asarray(acceleration, float)))
    robot.step = logged
    return path


def state_on(path, t_ns):
    """Return the plant's (position, velocity) at ``t_ns``, exactly, from its path."""
    ends = [entry[0] for entry in path]
    i = bisect.bisect_left(ends, t_ns)
    start_ns, position, velocity, _ = path[i - 1]
    return step_double_integrator(position, velocity, path[i][3], (t_ns - start_ns) * 1e-9)


def mismatch(path, commanded, start_ns, end_ns):
    """
    Bound what an agent's extrapolation over [start_ns, end_ns] can miss, per axis.

    ``commanded`` is [(since ns, u)] of the agent's inputs, oldest first; the path says what
    the robot applied. Returns (int |a - u| dt, int |a - u| (end - t) dt): the most the
    velocity and the position of a sample at end_ns can be off, whatever the odometry's stamp
    in the interval.
    """
    since = [t for t, _ in commanded]
    times = sorted({start_ns, end_ns, *(t for t in since if start_ns < t < end_ns),
                    *(entry[0] for entry in path if start_ns < entry[0] < end_ns)})
    ends = [entry[0] for entry in path]
    velocity, position = 0.0, 0.0
    for a, b in zip(times, times[1:]):
        applied = path[bisect.bisect_left(ends, b)][3][:2]
        j = bisect.bisect_right(since, a) - 1
        assumed = commanded[j][1] if j >= 0 else 0.0
        gap = np.abs(applied - assumed)
        velocity = velocity + gap * (b - a) * 1e-9
        position = position + gap * ((end_ns - a) ** 2 - (end_ns - b) ** 2) * 0.5e-18
    return velocity, position


def paper_lyapunov(p, v, transform):
    """V(x_k) = sqrt(sum_i |T^-1 (x_i - mean(x))|^2) per sample, over agents and axes."""
    t_inv = np.linalg.inv(transform)

    def squared(k, i, d):
        y = t_inv @ [p[k, i, d] - p[k, :, d].mean(), v[k, i, d] - v[k, :, d].mean()]
        return float(y @ y)
    return [math.sqrt(sum(squared(k, i, d) for i in range(p.shape[1]) for d in range(p.shape[2])))
            for k in range(p.shape[0])]


def sampled_law_inputs(config, p, v):
    """u_k = -L_k (k_p p_k + k_v v_k) of every sample k, from the sampled states p, v."""
    gain, _ = controller(config.region)
    schedule = draw_schedule(config)
    return np.array([-(laplacian(schedule.weights[schedule.topology_index[k]])
                       @ (gain[0] * p[k] + gain[1] * v[k])) for k in range(config.steps)])


def test_a_double_integrator_team_applies_the_sampled_law_and_measures_what_its_robot_did():
    """
    Each robot is driven by the sampled law, and each sample is its robot's state then.

    Robot i samples at s_k (on /consensus/timing) and commands u_k = -L_k K x(t_k), computed
    here from the sampled states, from c_k on. The plants' exact paths are logged: every
    acceleration a robot integrated is one of its u_k, in order. A sample is the newest
    odometry (exact: no noise) advanced to s_k under the inputs the agent commanded; it misses
    only what the robot's own latency changed: while a command was on its way, the robot still
    had the input before. So |v_sampled - v(s_k)| <= int |a - u| dt and |p_sampled - p(s_k)| <=
    int |a - u| (s_k - t) dt over the state_timeout before s_k (the oldest odometry an agent
    uses), plus rounding (1e-9). CI found samples advanced under u_k from before c_k.
    """
    config = team_config()
    paths = []
    supervisor, _, _ = run_team(config, watch_plants=lambda plants: paths.extend(
        path_of(plant) for plant in plants))
    report = supervisor.report
    assert report["outcome"] == "finished", report["reason"]
    got = supervisor.trajectories()
    p, v = got["position"][0], got["velocity"][0]
    assert report["final_disagreement"] < 0.5 * supervisor.machine.disagreement[0]
    # the report's V is the paper's V of these samples. It need not fall at every sample: the
    # robots took each u_k late (delay_within_certificate is False below), and the certificate
    # covers u_k from t_k on; on a loaded CI machine it rose once by 0.1 %.
    lyapunov = supervisor.machine.lyapunov
    assert np.allclose(lyapunov, paper_lyapunov(p, v, np.array(report["T"])), rtol=1e-9, atol=0)
    assert lyapunov[-1] < 0.5 * lyapunov[0]

    timing = {(i, k): (s, c) for i, k, s, c in supervisor.machine.timing}
    assert len(timing) == config.agents * (config.steps + 1)
    inputs = sampled_law_inputs(config, p, v)
    checked = 0
    for i in range(config.agents):
        commanded = [(timing[i, k][1], inputs[k, i]) for k in range(config.steps)]
        applied = np.array([entry[3][:2] for entry in paths[i] if entry[0] <= commanded[-1][0]])
        applied = applied[applied.any(axis=1)]    # zero: before the first command
        same = np.isclose(applied[:, None], inputs[None, :, i], rtol=0, atol=1e-12).all(axis=2)
        order = [np.flatnonzero(row).tolist() for row in same]   # the k of each, one each
        assert all(len(matches) == 1 for matches in order), f"robot {i} had an input not u_k"
        assert [m[0] for m in order] == sorted(m[0] for m in order), f"robot {i}: out of order"
        for k in range(config.steps + 1):
            position, velocity = state_on(paths[i], timing[i, k][0])
            start = timing[i, k][0] - int(STATE_TIMEOUT * 1e9)
            dv, dp = mismatch(paths[i], commanded, start, timing[i, k][0])
            assert np.all(np.abs(v[k, i] - velocity[:2]) <= dv + 1e-9), (i, k)
            assert np.all(np.abs(p[k, i] - position[:2]) <= dp + 1e-9), (i, k)
            checked += 1
    assert checked == config.agents * (config.steps + 1)

    delays = [(c - s) * 1e-9 for (s, c) in timing.values() if c is not None]
    reported = report["timing"]
    # the report is written once the last states are in, before their commands are timed; its
    # delays are the records' (how long they are is the machine's: a soak's load made one 0.97 s)
    assert reported["records"] >= config.agents * config.steps
    command_delay = reported["command_delay_s"]
    assert 0 < min(delays) <= command_delay["p50"] <= command_delay["max"] <= max(delays)
    assert reported["certified_input_delay_s"] == 0.0   # the paper's certificate: u_k at t_k
    assert reported["delay_within_certificate"] is False


class NoiseSpy:
    """A plant's noise generator that remembers every draw (the bound needs the largest)."""

    def __init__(self, rng):
        self.rng, self.drawn = rng, [0.0]

    def normal(self, *args):
        values = self.rng.normal(*args)
        self.drawn.append(float(np.abs(values).max()))
        return values


@pytest.mark.parametrize("noise", [0.0, 0.002], ids=["exact odometry", "noisy odometry"])
def test_a_double_integrator_team_stays_within_its_bound_of_the_simulator(noise):
    """
    The robots' samples against ``simulate`` on the same schedule, within a bound stated here.

    e_k = x_k (robots, sampled) - x_k (simulator) obeys e_(k+1) = S_k e_k + w_k exactly, with
    S_k the sampled law of the schedule (Phi, Gamma and L_k written out here) and w_k what the
    robots did other than the model, per agent and axis:
      |w_v| <= |u| |H - h| + int |a - u| dt + eta_v(k+1) + eta_v(k),
      |w_p| <= (|v| + eta_v(k)) |H - h| + |u| |H^2 - h^2| / 2 + int |a - u| (s_(k+1) - t) dt
               + eta_p(k+1) + eta_p(k) + h eta_v(k),
    H = s_(k+1) - s_k the interval its robot really had (paced sampling jitter), a the
    accelerations its plant integrated at 200 Hz (the command delay: u_(k-1) until the first
    step after u_k arrived), eta the sample's error from the robot's latency (as in the test
    above) and from the odometry's noise n (the largest draw of the plants' in the run): + n
    (velocity), + n (1 s + STATE_TIMEOUT) (position: the velocity's noise advanced over at most
    the state timeout). So |e_(k+1)| <= |S_k...S_0 e_0| + sum_j |S_k...S_(j+1)| |w_j|, + 1e-9.
    Leaving the noise out of eta fails the noisy variant.
    """
    config = team_config()
    paths, spies = [], []

    def watch(plants):
        paths.extend(path_of(plant) for plant in plants)
        for plant in plants:
            plant.rng = NoiseSpy(plant.rng)
            spies.append(plant.rng)

    supervisor, _, _ = run_team(config, watch_plants=watch, plant=[
        Parameter("position_noise", value=noise), Parameter("velocity_noise", value=noise)])
    assert supervisor.report["outcome"] == "finished", supervisor.report["reason"]
    largest_noise = max(max(spy.drawn) for spy in spies)
    assert (largest_noise > 0) == (noise > 0)
    got = supervisor.trajectories()
    p, v = got["position"][0], got["velocity"][0]
    gain, transform = controller(config.region)
    expected = simulate(config, gain, transform, runs=1, save_trajectories=True)
    error = np.stack([p - expected.position[0], v - expected.velocity[0]], axis=-1)
    tightness = []

    schedule = draw_schedule(config)
    laplacians = [laplacian(schedule.weights[schedule.topology_index[k]])
                  for k in range(config.steps)]
    inputs = sampled_law_inputs(config, p, v)
    timing = {(i, k): (s, c) for i, k, s, c in supervisor.machine.timing}
    n, agents = config.agents, range(config.agents)

    def latency_error(i, k):
        """(eta_v, eta_p) of robot i's sample k: its path's (the test above's bound), noise."""
        commanded = [(timing[i, j][1], inputs[j, i]) for j in range(k)]
        start = timing[i, k][0] - int(STATE_TIMEOUT * 1e9)
        velocity, position = mismatch(paths[i], commanded, start, timing[i, k][0])
        return velocity + largest_noise, position + largest_noise * (1 + STATE_TIMEOUT)

    def stacked(x):
        """(N, dimensions, 2) -> (2N, dimensions): the positions, then the velocities."""
        return np.concatenate([x[:, :, 0], x[:, :, 1]])

    eta = [latency_error(i, 0) for i in agents]
    products, disturbances = [np.eye(2 * n)], []   # products[j] = S_k ... S_j; I for w_k
    for k in range(config.steps):
        h, lap = schedule.h_ns[k] * 1e-9, laplacians[k]
        sampled_law = np.block([
            [np.eye(n) - (h * h / 2) * gain[0] * lap, h * np.eye(n) - (h * h / 2) * gain[1] * lap],
            [-h * gain[0] * lap, np.eye(n) - h * gain[1] * lap]])
        eta_next = [latency_error(i, k + 1) for i in agents]
        w = np.zeros((config.agents, config.dimensions, 2))
        for i in agents:
            start, end = timing[i, k][0], timing[i, k + 1][0]
            interval, u = (end - start) * 1e-9, np.abs(inputs[k, i])
            off_v, off_p = mismatch(paths[i], [(start, inputs[k, i])], start, end)
            jitter = abs(interval - h)
            (now_v, now_p), (next_v, next_p) = eta[i], eta_next[i]
            w[i, :, 1] = u * jitter + off_v + next_v + now_v
            w[i, :, 0] = ((np.abs(v[k, i]) + now_v) * jitter + u * abs(interval ** 2 - h ** 2) / 2
                          + off_p + next_p + now_p + h * now_v)
        eta = eta_next
        disturbances.append(stacked(w))
        products = [sampled_law @ m for m in products] + [np.eye(2 * n)]
        bound = np.abs(products[0] @ stacked(error[0])) + sum(
            np.abs(products[j + 1]) @ disturbances[j] for j in range(k + 1))
        assert np.all(np.abs(stacked(error[k + 1])) <= bound + 1e-9), (k + 1, error[k + 1], bound)
        tightness.append(np.abs(stacked(error[k + 1])).max() / bound.max())
    assert np.abs(error).max() > 1e-6          # the robots are no exact model: the bound is used
    assert max(tightness) > 0.05               # and it is no empty one: within 20x somewhere


def test_a_unicycle_team_reaches_rendezvous_with_its_hand_points():
    config = team_config(steps=40)
    supervisor, plants, _ = run_team(config, drive="unicycle", command="twist")
    assert supervisor.report["outcome"] == "finished", supervisor.report["reason"]
    disagreement = supervisor.machine.disagreement
    assert disagreement[-1] < 0.5 * disagreement[0]
    hands = np.array([hand_point([r.robot.x, r.robot.y], r.robot.yaw, OFFSET) for r in plants])
    start, _ = initial_state(config)
    assert np.ptp(hands, axis=0).max() < 0.5 * np.ptp(start, axis=0).max()


def command_spy(topic, kind):
    """Return ``guests`` for run_team (a node keeping every message on ``topic``), and the list."""
    received = []

    def guests(context):
        node = rclpy.create_node("spy", context=context)
        node.create_subscription(kind, topic, received.append, 10)
        return [node]
    return guests, received


@pytest.mark.parametrize("fault, parameters, reason", [
    ("stale odometry", [Parameter("odom_rate", value=0.25)], "old (state_timeout"),
    ("wrong frame", [Parameter("frame", value="odom")], "not the team's 'map'"),
])
def test_a_robot_whose_odometry_cannot_be_trusted_is_stopped(fault, parameters, reason):
    """Robot 0's agent fails with the reason, the run aborts, robot 0 is told to stand still."""
    config = team_config()
    guests, commands = command_spy("/robot_0/cmd_accel", AccelStamped)

    supervisor, _, agents = run_team(
        config, plant=parameters, guests=guests, timeout=60.0)
    assert supervisor.report["outcome"] == "aborted", supervisor.report["reason"]
    failures = [a.failure for a in agents if a.failure]
    assert failures and all(reason in f and "robot stopped" in f for f in failures), (
        failures, supervisor.report["reason"])
    last = commands[-1].accel.linear
    assert (last.x, last.y, last.z) == (0.0, 0.0, 0.0)


def test_odometry_that_is_not_finite_stops_the_robot():
    config = team_config()

    def guests(context):
        node = rclpy.create_node("bad_odometry", context=context)
        publisher = node.create_publisher(Odometry, "/robot_1/odom", 10)

        def poison():
            msg = Odometry()
            msg.header.frame_id, msg.pose.pose.orientation.w = "map", 1.0
            msg.pose.pose.position.x = math.nan
            publisher.publish(msg)
        node.create_timer(0.05, poison)
        return [node]

    supervisor, _, agents = run_team(config, guests=guests, timeout=60.0)
    assert supervisor.report["outcome"] == "aborted"
    assert "not finite" in agents[1].failure and "robot stopped" in agents[1].failure


def test_a_stopped_run_leaves_velocity_robots_commanded_to_stand_still():
    config = team_config(steps=1000)
    guests, commands = command_spy("/robot_2/cmd_vel", TwistStamped)

    supervisor, plants, _ = run_team(config, command="twist", guests=guests,
                                     until=lambda supervisor: supervisor.machine.k > 5)
    assert supervisor.machine.k > 5
    twist = commands[-1].twist
    assert (twist.linear.x, twist.linear.y, twist.angular.z) == (0.0, 0.0, 0.0)


def test_a_silent_supervisor_leaves_the_robots_commanded_to_stand_still():
    """The supervisor goes mid-run: each agent fails after supervisor_timeout, robot stopped."""
    config = team_config(steps=1000)
    guests, commands = command_spy("/robot_0/cmd_accel", AccelStamped)

    _, _, agents = run_team(
        config, guests=guests, agent=[Parameter("supervisor_timeout", value=1.0)],
        until=lambda supervisor: supervisor.machine.k > 5, silence_supervisor=True)
    assert all("supervisor silent for 1.0 s" in a.failure for a in agents), [
        a.failure for a in agents]
    accelerations = [(a.x, a.y, a.z) for a in (msg.accel.linear for msg in commands)]
    assert any(any(a) for a in accelerations), "robot 0 was never driven"
    assert accelerations[-1] == (0.0, 0.0, 0.0)


def robots_file(tmp_path, **overrides):
    """Write the team as the params file a user gives ``run``."""
    path = tmp_path / "robots.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {**TEAM, **overrides}}}))
    return path


def test_run_with_simulated_robots_in_processes_reports_the_command_delay(tmp_path):
    """Four robots of the three kinds, each with its agent in /robot_<i>, one process each."""
    from processes import finish, processes_mentioning

    config, out = robots_file(tmp_path, steps=20), tmp_path / "run"
    launcher = subprocess.Popen(
        [sys.executable, "-m", "sample_consensus.cli", "run", str(config), "--plant",
         "simulated", "--robots", "accel,velocity,unicycle", "--out", str(out), "--record",
         str(tmp_path / "bag")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        ((code, stdout, stderr),) = finish([launcher], timeout=120)
    finally:
        for pid in processes_mentioning(str(out)):
            os.kill(pid, signal.SIGKILL)
    assert code == 0, stderr
    assert "robots: command delay p50/p99/max" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "finished" and summary["paced"] is True
    assert summary["timing"]["records"] >= 4 * 20
    # supervisor, recorder, 4 agents and the 4 robots in one process (as one simulator)
    assert summary["launcher"]["processes"] == 7 and summary["launcher"]["left_running"] == []
    assert (out / "logs" / "plants.log").exists()
    trajectories = np.load(out / "trajectories.npz")
    disagreement, lyapunov = trajectories["disagreement"][0], trajectories["lyapunov"][0]
    # late commands are outside the certificate (u_k from t_k on): V falls over the run, not
    # necessarily at every sample
    assert summary["timing"]["delay_within_certificate"] is False
    assert lyapunov[-1] < lyapunov[0] and disagreement[-1] < disagreement[0]

    # the bag has every timing the summary had, and the last sample's too
    recorded = analyze(tmp_path / "bag")
    assert recorded["timing"]["records"] >= summary["timing"]["records"]
    assert (recorded["timing"]["command_delay_s"]["max"]
            >= summary["timing"]["command_delay_s"]["max"])
    assert recorded["timing"]["sampling_jitter_s"]["p50"] == pytest.approx(
        summary["timing"]["sampling_jitter_s"]["p50"], abs=5e-3)


def test_ctrl_c_of_run_leaves_every_robot_commanded_to_stand_still(tmp_path):
    """
    SIGINT to ``run --plant simulated`` mid-run: the last command each robot got is zero.

    A spy in this process (on the run's domain) keeps every command of the four robots, two
    velocity-commanded and two acceleration-commanded; the launcher ends the agents first, and
    each agent's last word is its stand-still, acknowledged before its process ends.
    """
    from processes import end, processes_mentioning

    config, out = robots_file(tmp_path, steps=1000), tmp_path / "run"
    kinds = {i: ("cmd_vel", TwistStamped) if i % 2 == 0 else ("cmd_accel", AccelStamped)
             for i in range(4)}
    context = rclpy.Context()
    rclpy.init(context=context)
    spy = rclpy.create_node("spy", context=context)
    received = {i: [] for i in kinds}
    for i, (topic, kind) in kinds.items():
        spy.create_subscription(kind, f"/robot_{i}/{topic}", received[i].append, 100)
    launcher = subprocess.Popen(
        [sys.executable, "-m", "sample_consensus.cli", "run", str(config), "--plant",
         "simulated", "--robots", "velocity,accel", "--domain-id", os.environ["ROS_DOMAIN_ID"],
         "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    moving = {i: False for i in kinds}

    def commanded(msg):
        vector = msg.twist.linear if hasattr(msg, "twist") else msg.accel.linear
        return (vector.x, vector.y, vector.z)
    try:
        with Spinner(context, [spy]) as spinner:
            deadline = time.monotonic() + 90
            spinner.run(lambda: time.monotonic() > deadline or all(
                any(any(commanded(m)) for m in received[i]) for i in kinds))
            moving = {i: any(any(commanded(m)) for m in received[i]) for i in kinds}
            assert all(moving.values()), f"not every robot was driven within 90 s: {moving}"
            launcher.send_signal(signal.SIGINT)
            spinner.run(lambda: launcher.poll() is not None or time.monotonic() > deadline + 60)
            _, stderr = launcher.communicate(timeout=10)
            quiet_until = time.monotonic() + 0.5
            spinner.run(lambda: time.monotonic() > quiet_until)
        assert launcher.returncode == 130, stderr
        last = {i: commanded(received[i][-1]) for i in kinds}
        assert all(value == (0.0, 0.0, 0.0) for value in last.values()), last
        assert received[0][-1].twist.angular.z == 0.0
        assert processes_mentioning(str(out)) == []
    finally:
        end(launcher, str(out), interrupt=False)
        spy.destroy_node()
        rclpy.try_shutdown(context=context)


def test_with_a_certified_delay_bound_v_is_of_x_and_the_input_held_before():
    """
    A config with input_delay: the supervisor's V is of z_k = [x_k; u_(k-1)], in the delayed T.

    Recomputed here from the sampled states alone: u_(k-1) = -L_(k-1) (k_p p + k_v v)_(k-1),
    u_(-1) = 0, V = sqrt(sum_i |T^-1 (z_i - mean z)|^2) with the certificate's T.
    """
    config = team_config(steps=20, h_min=0.2, input_delay=[0.0, 0.04])
    supervisor, _, _ = run_team(config)
    report = supervisor.report
    assert report["outcome"] == "finished", report["reason"]
    transform = np.array(report["T"])
    assert transform.shape == (3, 3)
    got = supervisor.trajectories()
    p, v = got["position"][0], got["velocity"][0]
    inputs = sampled_law_inputs(config, p, v)
    expected = []
    for k in range(config.steps + 1):
        held = inputs[k - 1] if k else np.zeros_like(p[0])
        z = np.stack([p[k], v[k], held], axis=-1)
        e = (z - z.mean(axis=0)) @ np.linalg.inv(transform).T
        expected.append(np.sqrt((e * e).sum()))
    np.testing.assert_allclose(got["lyapunov"][0], expected, rtol=1e-9)
    assert report["timing"]["certified_input_delay_s"] == 0.04
    assert report["timing"]["interval_s"]["min"] >= 0.2 - 0.01   # intervals drawn from [0.2, 0.4)


def test_run_refuses_a_robot_team_whose_delay_bound_the_gain_does_not_certify(tmp_path):
    """h_min = tau_max certifies no delay (test_delay.py): refused in one line, nothing started."""
    config = robots_file(tmp_path, steps=20, h_min=0.04, input_delay=[0.0, 0.04])
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "sample_consensus.cli", "run", str(config), "--plant", "simulated",
         "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    assert "is not certified for delays up to 0.04 s with h_min 0.04 s" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not out.exists()
    without_robots = subprocess.run(
        [sys.executable, "-m", "sample_consensus.cli", "run", str(config), "--out", str(out)],
        capture_output=True, text=True, timeout=120)
    assert without_robots.returncode == 2 and "agents on robots" in without_robots.stderr


def test_under_sim_time_the_team_is_paced_by_clock_and_timed_in_it():
    """
    /clock runs 5 times the wall: the run takes its h_k in ROS time, a fraction of it in wall time.

    The supervisor waits h_k of ROS time between samples, so its report (in ROS seconds) lasts
    at least the sum of h_k; the wall time is far below it. The robots' intervals, on the agents'
    clocks, are the h_k in ROS time too (the plants integrate on it): their median ratio to h_k
    is near 1, where wall-clock stamps would make it 1/5, and an agent's clock never runs back.
    (Each one is not near 1: a 0.2 s stall of the loaded executor is a whole second of ROS time,
    and CI saw an interval of 2.05 s for h < 1 s; and each node reads /clock by its own
    subscription, so an agent whose clock lagged on the loaded executor stamped two samples
    alike: an interval of 0, where the shortest h_k is 55 ms, two /clock ticks of 25 ms.)
    """
    config = team_config(steps=20, hmax=1.0)
    # STATE_TIMEOUT is in ROS time too: 2 s of it is 0.4 s of a loaded executor's wall time
    speed, period = 5.0, 0.005

    def guests(context):
        node = rclpy.create_node("simulator_clock", context=context)
        publisher = node.create_publisher(Clock, "/clock", 10)
        started = time.monotonic()

        def tick():
            elapsed = (time.monotonic() - started) * speed
            publisher.publish(Clock(clock=Time(sec=100 + int(elapsed),
                                               nanosec=int(elapsed % 1 * 1e9))))
        node.create_timer(period, tick)
        return [node]

    running = []   # wall instants, within 0.1 s, while the run was on (its start needs discovery)

    def until(supervisor):
        if supervisor.machine.k >= 0 and not supervisor.done:
            running.append(time.monotonic())
        return supervisor.done

    supervisor, _, _ = run_team(
        config, guests=guests, every=[Parameter("use_sim_time", value=True)],
        until=until, timeout=60.0)
    wall = running[-1] - running[0] + 0.2
    report = supervisor.report
    assert report["outcome"] == "finished", report["reason"]
    scheduled = float(draw_schedule(config).h_ns.sum()) * 1e-9
    assert report["wall_time_s"] >= scheduled
    assert wall < scheduled, (wall, scheduled)
    sampled = {(i, k): s for i, k, s, _ in supervisor.machine.timing}
    h_ns = draw_schedule(config).h_ns
    ratios = [(sampled[i, k + 1] - sampled[i, k]) / h_ns[k]
              for i in range(config.agents) for k in range(config.steps)]
    assert min(ratios) >= 0 and 0.5 < np.median(ratios) < 2.0, np.median(ratios)
    assert report["timing"]["interval_s"]["min"] >= 0
