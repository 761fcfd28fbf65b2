"""Agent nodes running models other than the double integrator, and the state layout they use."""

import json
import subprocess
import sys

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from sample_consensus import protocol
from sample_consensus.config import from_mapping, load_config
from sample_consensus.errors import InputError
from sample_consensus.launch import run_in_process
from sample_consensus.models import model_matrices
from sample_consensus.simulate import simulate_linear
from sample_consensus.state_layout import MAX_STATE_MAGNITUDE, StateLayout
from sample_consensus.synthesis import synthesize
from conftest import CONFIG_DIR

REGION = dict(hmax=0.5, lambda_min=0.5, lambda_max=4.0)


@pytest.mark.parametrize(
    "dimensions,states,inputs", [(1, 1, 1), (2, 2, 1), (3, 2, 1), (2, 3, 1), (1, 2, 2), (3, 4, 2)]
)
def test_state_layout_round_trip_and_joint_state_convention(dimensions, states, inputs):
    layout = StateLayout(dimensions, states, inputs)
    rng = np.random.default_rng(states)
    state, held = rng.normal(size=(dimensions, states)), rng.normal(size=(dimensions, inputs))
    msg = protocol.state_message(2, 5, state, held, layout)
    # JointState: each of position, velocity, effort is empty or as long as name
    assert all(
        len(array) in (0, len(msg.name)) for array in (msg.position, msg.velocity, msg.effort)
    )
    assert len(set(msg.name)) == len(msg.name)
    stamp_ns, [(index, values)] = protocol.decode_states(msg, 3, layout)
    assert (index, stamp_ns) == (2, 5) and values == state.ravel().tolist()
    if layout.per_axis:  # one joint per axis, the held input as effort
        assert (
            list(msg.name) == ["x", "y", "z"][:dimensions]
            and list(msg.effort) == held[:, 0].tolist()
        )
        assert list(msg.position) == state[:, 0].tolist()


@pytest.mark.parametrize("dimensions,states,inputs", [(2, 2, 1), (1, 1, 1), (3, 4, 2)])
def test_published_bytes_are_the_state_and_batch_messages(dimensions, states, inputs):
    """What the agents publish (serialized_states) deserializes to state_message/batch_message."""
    from rclpy.serialization import deserialize_message

    layout = StateLayout(dimensions, states, inputs)
    rng = np.random.default_rng(inputs + states)
    parts = [(i, rng.normal(size=(dimensions, states)), rng.normal(size=(dimensions, inputs)))
             for i in (3, 1)]
    lone = deserialize_message(protocol.serialized_states(None, 9, parts[:1], layout), JointState)
    assert lone == protocol.state_message(*parts[0][:1], 9, *parts[0][1:], layout)
    batch = deserialize_message(protocol.serialized_states("agent_host_1", 9, parts, layout),
                                JointState)
    assert batch == protocol.batch_message("agent_host_1", 9, parts, layout)


@pytest.mark.parametrize("dimensions,states,inputs", [(2, 2, 1), (1, 1, 1), (2, 3, 1)])
def test_a_batch_of_a_process_s_agents_decodes_to_each_agent_s_own_state(
        dimensions, states, inputs):
    """One message for agents 4, 0 and 2: each decodes as its lone message would."""
    layout = StateLayout(dimensions, states, inputs)
    rng = np.random.default_rng(dimensions + states)
    parts = [(i, rng.normal(size=(dimensions, states)), rng.normal(size=(dimensions, inputs)))
             for i in (4, 0, 2)]
    batch = protocol.batch_message("agent_host_0", 7, parts, layout)
    assert batch.name[:len(layout.joint_names())] == [
        f"agent_4/{joint}" for joint in layout.joint_names()]
    assert all(len(array) in (0, len(batch.name))
               for array in (batch.position, batch.velocity, batch.effort))
    lone = [protocol.decode_states(protocol.state_message(i, 7, s, h, layout), 5, layout)
            for i, s, h in parts]
    assert protocol.decode_states(batch, 5, layout) == (7, [states for _, [states] in lone])


def test_a_batch_with_one_agent_s_value_not_finite_is_refused_whole_naming_its_process():
    """A process's message is checked at once: one bad value refuses every agent's state in it."""
    layout = StateLayout(2, 2, 1)
    parts = [(i, np.ones((2, 2)), np.zeros((2, 1))) for i in (0, 1, 2)]
    batch = protocol.batch_message("agent_host_0", 7, parts, layout)
    batch.velocity[3] = float("inf")   # agent 1's y
    with pytest.raises(InputError, match="state from agent_host_0: state values must be finite"):
        protocol.decode_states(batch, 3, layout)


@pytest.mark.parametrize("value", [1.1e100, -1.7e308])
def test_a_state_beyond_the_magnitude_bound_is_refused_and_the_bound_itself_is_taken(value):
    """Finite but near the float limit, k_p p + k_v v overflows, and 0 * inf poisons a product."""
    layout = StateLayout(2, 2, 1)
    forged = protocol.state_message(1, 7, np.array([[0.0, value], [0.0, 0.0]]), np.zeros((2, 1)),
                                    layout)
    with pytest.raises(InputError, match="state from agent_1: state values must be finite, of "
                                         "magnitude at most 1e"):
        protocol.decode_states(forged, 3, layout)
    bound = protocol.state_message(1, 7, np.full((2, 2), -MAX_STATE_MAGNITUDE), np.zeros((2, 1)),
                                   layout)
    assert protocol.decode_states(bound, 3, layout)[1] == [(1, [-MAX_STATE_MAGNITUDE] * 4)]


def test_a_forged_state_near_the_float_limit_leaves_a_process_s_inputs_finite():
    """
    Agent 2, no neighbour of agent 0, forged first at 1.7e308: L_02 z_2 must stay 0.

    With a gain of |k_p| + |k_v| > 1 its z_2 = k_p p + k_v v was inf, and 0 * inf = NaN turned
    agent 0's input, row 0 of the process's product, into NaN: a sender the law ignores broke it.
    """
    from sample_consensus.lockstep import HoldInput
    from sample_consensus.lockstep.agent import HostMachine
    from sample_consensus.schedule import draw_schedule, initial_model_state

    config = from_mapping(dict(agents=3, dimensions=1, hmax=0.1, lambda_min=1.0, lambda_max=3.0,
                               switch_every=1, steps=2, seed=1, gain=[0.8, 0.9]))
    layout = StateLayout.of(config)
    path = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])   # spectrum {1, 3}
    stamp = int(draw_schedule(config).stamps_ns[0])
    host = HostMachine(config, [0])
    host.agents[0].started = True
    host.on_topology(0, path)
    host.on_sample(0, stamp, 0)
    forged = protocol.serialized_states(
        None, stamp, [(2, np.full((1, 2), 1.7e308), np.zeros((1, 1)))], layout)
    try:
        actions = host.on_states(*protocol.decode_serialized_states(forged, 3, layout))
    except InputError as error:    # what the node does with a message it cannot decode
        actions = host.on_malformed_state(str(error))
    assert not [a for a in actions if isinstance(a, HoldInput)]
    x = initial_model_state(config, layout.states)
    actions = host.on_states(stamp, [(1, x[1].ravel().tolist())])
    (held,) = [a.held_input for a in actions if isinstance(a, HoldInput)]
    expected = 0.8 * (x[1][0, 0] - x[0][0, 0]) + 0.9 * (x[1][0, 1] - x[0][0, 1])   # K (x_1 - x_0)
    assert np.isfinite(held).all() and held[0, 0] == pytest.approx(expected, rel=1e-12)
    assert host.dropped == {"malformed state": 1}


@pytest.mark.parametrize("names, why", [
    (["agent_1/x", "agent_1/y", "agent_1/x", "agent_1/y"], "once"),
    (["agent_1/y", "agent_1/x"], "of one agent"),
    (["agent_1/x", "agent_2/y"], "of one agent"),
    (["agent_9/x", "agent_9/y"], "of one agent"),
    (["agent_1/x"], "nor are its 1 joints"),
    ([], "nor are its 0 joints"),
])
def test_a_batch_that_does_not_name_whole_agents_once_is_refused(names, why):
    msg = JointState(name=names, position=[0.0] * len(names), velocity=[0.0] * len(names))
    msg.header.frame_id = "agent_host_0"
    with pytest.raises(InputError, match=why):
        protocol.decode_states(msg, 3, StateLayout(2, 2, 1))


def test_state_layout_refuses_a_state_of_another_model():
    vehicle, double_integrator = StateLayout(2, 3, 1), StateLayout(2, 2, 1)
    msg = protocol.state_message(0, 1, np.zeros((2, 2)), np.zeros((2, 1)), double_integrator)
    with pytest.raises(InputError, match="expected 6 and 0"):
        protocol.decode_states(msg, 3, vehicle)
    not_finite = JointState(position=[0.0, 1.0, float("nan")] * 2)
    not_finite.header.frame_id = "agent_1"
    with pytest.raises(InputError, match="must be finite"):
        protocol.decode_states(not_finite, 3, vehicle)


def certified_config(model, **extra):
    """Make a config of ``model`` with K and T from the synthesis (an independent computation)."""
    a, b = model_matrices(
        model, time_constant=extra.get("time_constant", 0.5), a=extra.get("A"), b=extra.get("B")
    )
    if model == "custom":
        extra = dict(extra, A=np.ravel(a).tolist(), B=np.ravel(b).tolist())
    result = synthesize(
        from_mapping(
            dict(agents=2, dimensions=1, switch_every=1, steps=1, seed=0, **REGION)
        ).region,
        a,
        b,
    )
    assert result.verification.certified
    return dict(
        model=model,
        gain=result.gain.ravel().tolist(),
        transform=result.transform.ravel().tolist(),
        **extra
    )


@pytest.mark.processes
@pytest.mark.parametrize(
    "model",
    [
        # |1 - 0.9 h lambda| <= 0.8 on the region
        dict(model="single_integrator", gain=[0.9], transform=[1.0]),
        ("damped_double_integrator", {}),
        ("vehicle", dict(time_constant=0.3)),
        # two inputs per axis
        ("custom", dict(A=[[0.0, 1.0], [0.0, 0.0]], B=[[1.0, 0.0], [0.0, 1.0]])),
    ],
)
def test_nodes_run_other_models_exactly_as_the_simulator(model):
    model = model if isinstance(model, dict) else certified_config(model[0], **model[1])
    config = from_mapping(
        dict(agents=5, dimensions=2, switch_every=4, steps=60, seed=13, **REGION, **model)
    )
    supervisor = run_in_process(config, timeout=60)
    assert (
        supervisor.report["outcome"] == "finished" and supervisor.report["dropped_messages"] == {}
    )
    a, b = config.system()
    gain, transform = np.array(config.gain).reshape(b.shape[1], -1), np.array(
        config.transform
    ).reshape(a.shape)
    expected = simulate_linear(config, a, b, gain, transform, save_trajectories=True)
    got = supervisor.trajectories()
    np.testing.assert_allclose(got["state"], expected.state, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(got["h"], expected.h)
    assert np.all(np.diff(got["lyapunov"][0]) < 0)


def cli(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "sample_consensus.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.processes
def test_vehicle_team_in_processes_is_recorded_and_reproduced_from_its_bag(tmp_path):
    config_file = CONFIG_DIR / "vehicle.yaml"
    out = cli(
        "run",
        config_file,
        "--steps",
        80,
        "--agents-per-process",
        2,
        "--record",
        tmp_path / "bag",
        "--out",
        tmp_path / "run",
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["outcome"] == "finished" and summary["lyapunov_decreased_every_sample"] is True
    config = load_config(config_file, steps=80)
    a, b = config.system()
    expected = simulate_linear(
        config, a, b, np.array(summary["K"]), np.array(summary["T"]), save_trajectories=True
    )
    data = np.load(tmp_path / "run" / "trajectories.npz")
    assert data["state"].shape == (1, 81, 6, 2, 3)
    np.testing.assert_allclose(data["state"], expected.state, rtol=1e-9, atol=1e-12)
    analysis = cli("analyze", tmp_path / "bag", "--json")
    assert analysis.returncode == 0, analysis.stderr
    report = json.loads(analysis.stdout)
    assert report["simulator_agrees"] is True and report["samples"] == 81
    figure = cli("plot", tmp_path / "bag", "--out", tmp_path / "run.png")
    assert figure.returncode == 0 and (tmp_path / "run.png").stat().st_size > 0, figure.stderr


def test_nodes_ask_for_k_and_t_of_other_models(tmp_path):
    config = tmp_path / "vehicle.yaml"
    config.write_text(
        "/**:\n  ros__parameters:\n    agents: 3\n    dimensions: 1\n    hmax: 0.5\n    "
        "lambda_min: 0.5\n"
        "    lambda_max: 4.0\n    switch_every: 5\n    steps: 10\n    seed: 1\n    model: "
        "vehicle\n"
    )
    out = cli("run", config, "--out", tmp_path / "out")
    assert out.returncode == 2 and "the nodes need K and T in the config" in out.stderr
    not_certified = (
        config.read_text()
        + "    gain: [5.0, 5.0, 5.0]\n    transform: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n"
    )
    config.write_text(not_certified)
    out = cli("run", config, "--out", tmp_path / "out")
    assert out.returncode == 2 and "not certified" in out.stderr


def test_certify_reads_model_region_k_and_t_from_a_run_config(tmp_path):
    ok = cli("certify", "--config", CONFIG_DIR / "vehicle.yaml", "--json")
    assert ok.returncode == 0, ok.stderr
    config = load_config(CONFIG_DIR / "vehicle.yaml")
    report = json.loads(ok.stdout)
    assert np.ravel(report["K"]).tolist() == list(config.gain) and np.ravel(
        report["T"]
    ).tolist() == list(config.transform)
    assert report["certified"] and report["certified_rate"] > 0
    too_strong = tmp_path / "too_strong.yaml"
    too_strong.write_text(
        (CONFIG_DIR / "vehicle.yaml").read_text().replace("gain: [0.2", "gain: [5.2")
    )
    assert cli("certify", "--config", too_strong).returncode == 1
    mixed = cli("certify", "--config", CONFIG_DIR / "vehicle.yaml", "--hmax", 1)
    assert mixed.returncode == 2 and "--config" in mixed.stderr
    for args in (
        ("--config", CONFIG_DIR / "vehicle.yaml"),  # the heatmap of any model, from any source
        (
            "--model",
            "single_integrator",
            "--gain",
            0.9,
            "--transform",
            1,
            "--hmax",
            0.5,
            "--lambda-min",
            1,
            "--lambda-max",
            4,
        ),
    ):
        plotted = cli("certify", *args, "--plot", tmp_path / "heatmap.png")
        assert (
            plotted.returncode == 0 and (tmp_path / "heatmap.png").stat().st_size > 0
        ), plotted.stderr
        (tmp_path / "heatmap.png").unlink()
