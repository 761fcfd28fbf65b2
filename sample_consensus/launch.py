"""
Process launcher for `sample-consensus run`: a supervisor and the agents as separate processes.

Every child is started from the package's node entry points, in its own session so that a Ctrl-C
reaches the launcher, which then ends each child by its PID (SIGINT, then SIGTERM, then SIGKILL
after a grace period). A child failing ends the run; the launcher exits nonzero.
"""

from __future__ import annotations

import fcntl
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .config import ExperimentConfig
from .errors import InputError
from .robots import HAND_OFFSET, ROBOT_KINDS, hand_point
from .schedule import initial_state
from .lockstep import (AGENT_TIMEOUT, LOSS_POLICIES, NOT_READY, STARTING,
                       SUPERVISOR_START_TIMEOUT, SUPERVISOR_TIMEOUT, TRANSPORTS)


#: A line in which a child says why it ended ("agent: agent_5: supervisor silent ..."), or the
#: last line of a traceback ("ValueError: ..."); not a ROS log line nor a stack frame.
_SAID = re.compile(r"^[A-Za-z_][\w.-]*: ")


@dataclass
class Child:
    name: str
    process: subprocess.Popen
    log: Path
    agent_ids: tuple = ()
    robot: bool = False   # simulated robots: they run until ended, after their agents

    def tail(self, lines: int = 5) -> str:
        """
        Return what the child said of its end: its own "prog: why" lines, then its last lines.

        A stack dump after the reason (a shutdown that hung) would otherwise push the reason out.
        """
        try:
            text = self.log.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        said = [line for line in text if _SAID.match(line)][:3]
        return "\n".join(said + [line for line in text[-lines:] if line not in said])


@dataclass
class RunOptions:
    out: Path
    agents_per_process: int = 1
    paced: bool = False
    time_scale: float = 1.0
    domain_id: int | None = None         # None: a domain of the run's own (reserve_domain_id)
    discovery_range: str = "LOCALHOST"
    start_timeout: float = SUPERVISOR_START_TIMEOUT
    progress: object = None              # callable(dict) for each progress line
    record: Path | None = None  # bag folder: also run a recorder, which sample 0 waits for
    on_agent_loss: str = LOSS_POLICIES[0]
    agent_timeout: float = AGENT_TIMEOUT
    supervisor_timeout: float = SUPERVISOR_TIMEOUT
    agent_ids: list | None = None        # the agents this host runs (None: all)
    supervisor: bool = True              # whether this host runs the supervisor
    # ROS_STATIC_PEERS: the other hosts, where multicast does not pass
    static_peers: str | None = None
    transport: str = TRANSPORTS[0]       # TRANSPORTS: "udp" (no shared memory) or "shm"
    extra_env: dict = field(default_factory=dict)
    namespace: str | None = None  # pattern of each agent process's namespace, e.g. robot_{i}
    agent_ros_args: list = field(default_factory=list)  # more --ros-args for every agent process
    #: kinds (robots.ROBOT_KINDS) of the simulated robots, cycled over the agents; empty: the
    #: agents integrate their own model. Each robot and its agent live in /robot_<i>.
    robots: tuple = ()


NAMESPACE = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")

#: The largest ROS domain id: Fast DDS's ports (7400 + 250 id + ...) must fit in 16 bits.
MAX_DOMAIN_ID = 232
#: One lock file per ROS domain id: whoever holds the lock has the domain to itself on this host.
DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "sample_consensus_domains"


def reserve_domain_id():
    """
    Reserve a ROS domain id of its own: (id, lock).

    An id of 1..100 (valid for Fast DDS's default port mapping) that no other run or test session
    of this package on this host holds, and the open lock file that holds it until it is closed or
    the process ends (the kernel releases it even after SIGKILL).

    A random id alone collided between runs started in parallel, which then read each other's
    messages (a recorder once recorded another run's samples).
    """
    DOMAIN_LOCKS.mkdir(parents=True, exist_ok=True)
    for candidate in random.SystemRandom().sample(range(1, 101), 100):
        lock = open(DOMAIN_LOCKS / f"{candidate}.lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        return candidate, lock
    raise InputError(
        f"every ROS domain id 1..100 is held by another run on this host (locks in {DOMAIN_LOCKS})"
    )


def check_domain_id(domain_id: int | None, name: str = "domain id") -> None:
    """Refuse a ROS domain id past DDS's default port mapping (None: the run reserves one)."""
    if domain_id is not None and not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise InputError(f"{name}: must be in 0..{MAX_DOMAIN_ID}, where DDS's default port "
                         f"mapping ends (got {domain_id})")


def discovery_profile(transport: str = TRANSPORTS[0], discovery_range: str = "SUBNET") -> Path:
    """
    Return the Fast DDS profile of a transport: UDP (held to the loopback on LOCALHOST), or shm.

    "shm" is Fast DDS's built-in transports, shared memory on one host.
    """
    if transport not in TRANSPORTS:
        raise InputError(f"transport {transport!r}: not one of {', '.join(TRANSPORTS)}")
    if transport == "shm":
        name = "fastdds_discovery.xml"
    else:
        name = "fastdds_loopback.xml" if discovery_range == "LOCALHOST" else "fastdds_udp.xml"
    return Path(__file__).resolve().parent / name


def child_environment(options: RunOptions, domain_id: int) -> dict:
    """
    Return the environment of a run's processes: domain, discovery range, Fast DDS profile.

    UDP on LOCALHOST: rmw_fastrtps adds shared memory to any profile when the range is LOCALHOST,
    so the processes get SUBNET with a profile that holds UDP to the loopback interface: discovery
    and data stay on this host all the same, and no process touches shared memory.
    """
    env = {**os.environ, **options.extra_env}
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = options.discovery_range
    profile = discovery_profile(options.transport, options.discovery_range)
    if "FASTRTPS_DEFAULT_PROFILES_FILE" not in env:   # Fast DDS 2.x; a user's own profile wins
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
        if profile.name == "fastdds_loopback.xml":
            env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    if options.static_peers:
        env["ROS_STATIC_PEERS"] = options.static_peers
    env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "1")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def write_params(config: ExperimentConfig, path: Path) -> None:
    """Write the effective experiment (file plus overrides) as one parameter file."""
    path.write_text(
        yaml.safe_dump({"/**": {"ros__parameters": config.ros_parameters()}}, sort_keys=False)
    )


def agent_namespace(pattern: str, first_id: int) -> str:
    """
    Return the absolute namespace of the process whose first agent is ``first_id``.

    ``{i}`` in ``pattern`` stands for it; InputError if it is not a valid ROS namespace.
    """
    try:
        namespace = "/" + pattern.format(i=first_id).strip("/")
    except (KeyError, IndexError, ValueError) as error:
        raise InputError(
            f"namespace: {pattern[:80]!r} is not a pattern with {{i}} only ({error})"
        ) from None
    if not NAMESPACE.fullmatch(namespace):
        raise InputError(
            f"namespace: {namespace[:80]!r} is not a ROS namespace (names of letters, digits "
            f"and _, not starting with a digit, separated by /)"
        )
    return namespace


def agent_groups(ids: list[int], per_process: int) -> list[list[int]]:
    if per_process < 1:
        raise InputError(f"--agents-per-process: must be >= 1 (got {per_process})")
    return [ids[i:i + per_process] for i in range(0, len(ids), per_process)]


def _parameters(**values) -> list[str]:
    """Return ``-p name:=value`` for each of ``values``."""
    return [arg for name, value in values.items() for arg in ("-p", f"{name}:={value}")]


def _start(children: list[Child], name: str, argv: list[str], env: dict, logs: Path,
           stdout=None, agent_ids=(), robot: bool = False) -> Child:
    """
    Start a child and record it in ``children``, a Ctrl-C or SIGTERM held back meanwhile.

    A signal between the start and the record would end the launcher with a child it does not
    know of, left running; held, it is raised once the child is recorded (and ended with all).
    """
    held = []
    main_thread = threading.current_thread() is threading.main_thread()
    previous = {signum: signal.signal(signum, lambda number, frame: held.append(number))
                for signum in (signal.SIGINT, signal.SIGTERM)} if main_thread else {}
    try:
        log = logs / f"{name}.log"
        with open(log, "wb") as stream:
            process = subprocess.Popen(argv, env=env, stdout=stdout or stream, stderr=stream,
                                       stdin=subprocess.DEVNULL, start_new_session=True)
        child = Child(name, process, log, tuple(agent_ids), robot)
        children.append(child)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if held:
        signal.raise_signal(held[0])
    return child


def stop_children(children: list[Child], grace: float = 5.0) -> list[str]:
    """
    End every child still running, by PID: SIGINT, SIGTERM, then SIGKILL. Returns the killed.

    Before SIGKILL a child gets SIGUSR1: the node entry points dump every thread's Python stack
    to their log on it (faulthandler, even from inside a native call), so a hang says where.
    """
    killed = []
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [c for c in children if c.process.poll() is None]
        if not alive:
            break
        if sig == signal.SIGKILL:
            _signal_all(alive, signal.SIGUSR1)
            time.sleep(0.5)
        _signal_all(alive, sig)
        if sig == signal.SIGKILL:
            killed += [child.name for child in alive]
        deadline = time.monotonic() + grace
        for child in alive:
            try:
                child.process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    return killed


def _signal_all(children: list[Child], sig) -> None:
    for child in children:
        try:
            os.kill(child.process.pid, sig)
        except ProcessLookupError:
            pass


def stale_shared_memory(root: Path = Path("/dev/shm")) -> list[Path]:
    """
    Fast DDS segments and locks that no running process has open or mapped.

    A process killed with SIGKILL cannot remove its shared-memory segments; Fast DDS leaves them
    in /dev/shm. One that no process maps or holds open is garbage and safe to delete.
    """
    if not root.is_dir():
        return []
    candidates = {p for p in root.iterdir() if "fastrtps" in p.name or "fastdds" in p.name}
    if not candidates:
        return []
    in_use = set()
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            in_use |= shared_memory_of(int(proc.name), root)
    return sorted(
        p
        for p in candidates
        if str(p) not in in_use and not any(u.startswith(str(p)) for u in in_use)
    )


def shared_memory_of(pid: int, root: Path = Path("/dev/shm")) -> set[str]:
    """Return the paths under ``root`` that process ``pid`` maps or holds open (none once gone)."""
    found = set()
    try:
        found.update(line.split(maxsplit=5)[-1].strip()
                     for line in Path(f"/proc/{pid}/maps").read_text().splitlines()
                     if str(root) in line)
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            target = os.readlink(fd)
            if target.startswith(str(root)):
                found.add(target)
    except OSError:
        pass
    return found


def wait_until_started(out: Path, timeout: float = 60.0) -> None:
    """
    Wait until the supervisor of the run writing into ``out`` has started sample 0.

    Its log says so; TimeoutError after ``timeout`` s. For tests and benchmarks that act on a
    running team.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if said_it_started(out / "logs" / "supervisor.log"):
            return
        time.sleep(0.05)
    raise TimeoutError(f"the run in {out} did not start within {timeout:.0f} s")


def said_it_started(supervisor_log: Path) -> bool:
    """Tell whether the supervisor's log says that it has published sample 0."""
    try:
        return STARTING in supervisor_log.read_text(errors="replace")
    except OSError:
        return False


def processes_mentioning(text: str) -> list[int]:
    """
    Return the PIDs (not this one) whose command line contains ``text``.

    Every child of a run names its params file, so a run's folder finds all of its processes.
    """
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                cmdline = (
                    (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                )
            except OSError:
                continue
            if text in cmdline:
                found.append(int(entry.name))
    return found


def udp_receive_drops(pid: int) -> int:
    """
    Return how many datagrams the kernel dropped at the UDP sockets of ``pid``: a full buffer.

    Each one holds its writer's reliable stream to that process back until Fast DDS repairs it,
    which its writers' heartbeats start (every 3 s by default). OSError once ``pid`` is gone.
    """
    sockets = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            link = os.readlink(fd)
        except OSError:          # closed meanwhile
            continue
        if link.startswith("socket:["):
            sockets.add(link[len("socket:["):-1])
    dropped = 0
    for row in Path(f"/proc/{pid}/net/udp").read_text().splitlines()[1:]:
        fields = row.split()
        if fields[9] in sockets:
            dropped += int(fields[-1])
    return dropped


def remove_stale_shared_memory() -> int:
    removed = 0
    for path in stale_shared_memory():
        try:
            path.unlink()
            removed += 1
        except OSError:
            pass
    return removed


def _read_progress(stream, callback) -> None:
    """Pass the supervisor's progress records on."""
    for line in iter(stream.readline, b""):
        try:
            record = json.loads(line)
        except ValueError:
            continue
        if isinstance(record, dict) and "progress" in record and callback is not None:
            callback(record)


#: Starts a run makes: one whose processes did not all discover each other within the start
#: timeout (Fast DDS, rarely) is started once more, and the summary says so.
START_ATTEMPTS = 2


def run(config: ExperimentConfig, options: RunOptions) -> dict:
    """
    Run the distributed experiment; returns the summary. Raises RuntimeError on failure.

    A start that fails because discovery did not complete is retried (START_ATTEMPTS in all),
    with every process new; ``summary["launcher"]["failed_starts"]`` has the reasons. A run that
    fails before its first sample removes the output and bag folders it created.
    """
    if options.namespace:
        agent_namespace(options.namespace, 0)   # refused before any process starts
    check_domain_id(options.domain_id)
    created = [path for path in (options.out, options.record) if path and not Path(path).exists()]
    failed_starts = []
    domain_id, lock = (
        (options.domain_id, None) if options.domain_id is not None else reserve_domain_id()
    )
    try:
        for attempt in range(1, START_ATTEMPTS + 1):
            summary, failure = _run_once(config, options, domain_id)
            reason = str(summary.get("reason", ""))
            never_started = (
                summary.get("outcome") == "aborted"
                and summary.get("samples") == 0
                and NOT_READY in reason
            )
            if not never_started or attempt == START_ATTEMPTS:
                break
            failed_starts.append(reason)
            print(
                f"sample-consensus: the start failed ({reason}); starting every process again",
                file=sys.stderr,
            )
    finally:
        if lock is not None:
            lock.close()
    summary["launcher"]["start_attempts"] = attempt
    summary["launcher"]["failed_starts"] = failed_starts
    (options.out / "summary.json").write_text(json.dumps(summary, indent=2))
    if failure is not None and options.supervisor and summary.get("samples", 0) == 0:
        for path in created:
            shutil.rmtree(path, ignore_errors=True)
        reason = summary.get("reason") or "no sample was completed"
        raise RuntimeError(f"{failure} ({reason}); nothing kept: it failed before sample 0")
    if failure is not None:
        raise RuntimeError(failure)
    return summary


def _run_once(
    config: ExperimentConfig, options: RunOptions, domain_id: int
) -> tuple[dict, str | None]:
    """One start of every process, to the end; (summary, failure or None)."""
    out = options.out
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    for stale in ("summary.json", "trajectories.npz"):
        (out / stale).unlink(missing_ok=True)
    params = out / "params.yaml"
    write_params(config, params)
    env = child_environment(options, domain_id)
    python = [sys.executable, "-m"]
    ros_args = ["--ros-args", "--params-file", str(params)]
    groups = agent_groups(
        options.agent_ids if options.agent_ids is not None else list(range(config.agents)),
        options.agents_per_process,
    )

    started_at = time.monotonic()
    children: list[Child] = []
    reader = None
    try:
        observers = []
        if options.record is not None:
            bag = Path(options.record).resolve()
            _start(children, "recorder", [*python, "sample_consensus.recorder", "--ros-args",
                                          *_parameters(bag=bag)], env, logs)
            observers = _parameters(observers="[recorder]")
        supervisor = None
        if options.supervisor:
            settings = _parameters(
                out_dir=out.resolve(), paced=str(options.paced).lower(),
                time_scale=float(options.time_scale), start_timeout=float(options.start_timeout),
                on_agent_loss=options.on_agent_loss, agent_timeout=float(options.agent_timeout))
            supervisor = _start(children, "supervisor",
                                [*python, "sample_consensus.supervisor", *ros_args, *settings,
                                 *observers], env, logs, stdout=subprocess.PIPE)
            reader = threading.Thread(target=_read_progress,
                                      args=(supervisor.process.stdout, options.progress),
                                      daemon=True)
            reader.start()
        if options.robots:
            _start_plants(children, config, options, python, env, logs)
        for ids in groups:
            name = f"agents_{ids[0]}-{ids[-1]}" if len(ids) > 1 else f"agent_{ids[0]}"
            placed = (["-r", f"__ns:={agent_namespace(options.namespace, ids[0])}"]
                      if options.namespace else [])
            if options.robots:
                placed = _robot_agent_arguments(options, ids)
            _start(children, name,
                   [*python, "sample_consensus.agent", "--ids", ",".join(map(str, ids)), *ros_args,
                    *_parameters(supervisor_timeout=float(options.supervisor_timeout)), *placed,
                    *options.agent_ros_args], env, logs, agent_ids=ids)
        failure = _wait_for_the_end(children, supervisor, options, out / "summary.json")
    finally:
        # agents first: their last command (stand still) must reach robots that still listen
        killed = stop_children([c for c in children if not c.robot])
        killed += stop_children([c for c in children if c.robot])
        if killed or any(c.process.returncode == -signal.SIGKILL for c in children):
            remove_stale_shared_memory()  # a SIGKILLed process cannot remove its segments
        if reader is not None:
            reader.join(timeout=2.0)
    leftover = [c.name for c in children if c.process.poll() is None]
    summary_path = out / "summary.json"
    if summary_path.exists():
        summary = json.loads(summary_path.read_text())
    else:  # no supervisor here (it runs on another host), or it never wrote a report
        summary = {
            "outcome": (
                "agents finished" if failure is None and not options.supervisor else "failed"
            ),
            "agents": {c.name: c.process.returncode for c in children if c.agent_ids},
        }
    summary["launcher"] = {
        "processes": len(children),
        "agents_per_process": options.agents_per_process,
        "domain_id": domain_id,
        "discovery_range": options.discovery_range,
        "total_wall_time_s": time.monotonic() - started_at,
        "killed": killed,
        "left_running": leftover,
    }
    return summary, failure


def robot_kind(kinds, agent_id: int) -> tuple[str, str]:
    """(drive, command) of agent ``agent_id``'s robot: ``kinds`` (ROBOT_KINDS keys) in turn."""
    return ROBOT_KINDS[kinds[agent_id % len(kinds)]]


def robot_of(kinds, agent_id: int, position) -> tuple[str, str, list]:
    """(drive, command, initial pose [x, y, yaw]) of agent ``agent_id``'s robot at ``position``."""
    drive, command = robot_kind(kinds, agent_id)
    # a unicycle's hand point, not its axle, starts where the config puts the agent (heading 0)
    axle = hand_point(position, 0.0, -HAND_OFFSET if drive == "unicycle" else 0.0)
    return drive, command, [float(axle[0]), float(axle[1]), 0.0]


def _start_plants(children, config, options, python, env, logs) -> None:
    """
    Start every agent's simulated robot, each in /robot_<i>, in one process (as one simulator).

    Each robot's parameters go in a parameter file, a section per robot node.
    """
    positions = initial_state(config)[0]
    namespaces = [robot_namespace(agent_id) for agent_id in range(config.agents)]
    sections = {}
    for agent_id, namespace in enumerate(namespaces):
        drive, command, pose = robot_of(options.robots, agent_id, positions[agent_id])
        sections[f"{namespace}/plant"] = {"ros__parameters": {
            "drive": drive, "command": command, "initial_pose": pose}}
    parameters = logs / "plants.yaml"
    parameters.write_text(yaml.safe_dump(sections))
    _start(children, "plants",
           [*python, "sample_consensus.plant", "--robots", ",".join(namespaces),
            "--ros-args", "--params-file", str(parameters)], env, logs, robot=True)


def robot_namespace(agent_id: int) -> str:
    return f"/robot_{agent_id}"


def _robot_agent_arguments(options, ids) -> list[str]:
    """Return the ROS arguments that put agent ``ids[0]`` in its robot's namespace, driving it."""
    (agent_id,) = ids
    drive, command = robot_kind(options.robots, agent_id)
    return ["-r", f"__ns:={robot_namespace(agent_id)}",
            *_parameters(plant="external", drive=drive, command=command)]


def _wait_for_the_end(children: list[Child], supervisor: Child | None, options: RunOptions,
                      summary_path: Path) -> str | None:
    """
    Wait for the supervisor to decide the run (it detects lost agents itself, on any host).

    Then every other child (agents in the team, a recorder) must end by itself. Returns the
    failure, or None. An agent process that fails before the supervisor says it publishes
    sample 0 ends the wait at once: the supervisor would wait its whole start timeout for it,
    and a new start would fail alike.
    """
    others = [c for c in children if c is not supervisor and not c.robot]
    if supervisor is not None:
        started = False            # read from its log once an agent has failed, then kept
        while supervisor.process.poll() is None:
            failed = [c for c in others if c.agent_ids and c.process.poll()]
            if failed and not started:
                started = said_it_started(supervisor.log)
                if not started:
                    child = failed[0]
                    return (f"{child.name} exited with {child.process.returncode} before "
                            f"sample 0: {child.tail()}")
            time.sleep(0.05)
        # an agent's words (why it stopped) may never have reached the supervisor
        failed = [c for c in others if c.agent_ids and c.process.poll()]
        # agents end on the supervisor's final status, or on its silence after supervisor_timeout
        deadline = time.monotonic() + options.supervisor_timeout + 10.0
        while time.monotonic() < deadline and any(c.process.poll() is None for c in others):
            time.sleep(0.05)
        if supervisor.process.returncode != 0:
            before = (f"; before it, {failed[0].name} exited with {failed[0].process.returncode}: "
                      f"{failed[0].tail()}" if failed else "")
            return (f"supervisor exited with {supervisor.process.returncode}: "
                    f"{supervisor.tail()}{before}")
    else:
        while any(c.process.poll() is None for c in others):
            time.sleep(0.05)
    lost = (
        set(json.loads(summary_path.read_text()).get("lost_agents", []))
        if summary_path.exists()
        else set()
    )
    for child in others:
        if set(child.agent_ids) & lost:
            continue   # the run went on without it; one still stuck is ended with the rest
        code = child.process.poll()
        if code is None:
            return (f"{child.name} still running {options.supervisor_timeout + 10:.0f} s "
                    "after the run finished")
        if code != 0:
            return f"{child.name} exited with {code}: {child.tail()}"
    return None


def run_in_process(config: ExperimentConfig, timeout: float = 60.0, record: Path | None = None,
                   guests=None, groups=None, **supervisor_parameters):
    """
    Run the team and the supervisor (and a recorder into ``record``) as nodes of one process.

    ``groups`` are the agent ids of each host, as of a process each (default: one for all).
    ``guests(context)`` may add nodes of its own (the tests' hostile publishers). Returns the
    finished SupervisorNode (its report and trajectories); raises TimeoutError when the run does
    not end within ``timeout`` seconds. Uses a private rclpy context.
    """
    import rclpy
    from rclpy.parameter import Parameter

    from .agent import host_agents
    from .recorder import RecorderNode
    from .spin import run_nodes
    from .protocol import experiment_overrides
    from .supervisor import SupervisorNode

    context = rclpy.Context()
    rclpy.init(context=context)
    nodes = []
    try:
        overrides = experiment_overrides(config)
        extra = [Parameter(name, value=value) for name, value in supervisor_parameters.items()]
        recorder = None
        if record is not None:
            recorder = RecorderNode(
                context=context, parameter_overrides=[Parameter("bag", value=str(record))]
            )
            nodes.append(recorder)
            extra.append(Parameter("observers", value=["recorder"]))
        supervisor = SupervisorNode(context=context, parameter_overrides=overrides + extra)
        nodes.append(supervisor)
        for ids in groups or [range(config.agents)]:
            host, agents = host_agents(list(ids), context, overrides)
            nodes.extend([host, *agents])
        if guests is not None:
            nodes.extend(guests(context))
        deadline = time.monotonic() + timeout

        def finished() -> bool:
            return (
                supervisor.done and (recorder is None or recorder.done)
            ) or time.monotonic() > deadline

        run_nodes(nodes, context, finished)
        if not supervisor.done:
            raise TimeoutError(
                f"in-process run did not finish within {timeout} s (at sample "
                f"{supervisor.machine.k})"
            )
        return supervisor
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
