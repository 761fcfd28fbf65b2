"""
Separate network stacks on one machine: hosts in network namespaces, routed through one more.

For the multi-host test and benchmark (root and iproute2 needed; nothing here touches any
other network).

Each host namespace has one veth link to a router namespace, addresses 10.231.<i>.2/24 (the
router's end 10.231.<i>.1), and a default route through the router, which forwards IPv4 but not
multicast: Fast DDS's multicast discovery does not pass, static peers do. Everything is created
with a per-run prefix and removed on exit, also on failure.
"""

import contextlib
import os
import shutil
import subprocess

#: Where the system keeps administration tools that a plain user's PATH leaves out.
SYSTEM_TOOL_DIRS = "/usr/sbin:/sbin"


def ip_tool() -> str:
    """Return iproute2's ``ip``, on PATH or in the system's tool folders; OSError if neither."""
    found = shutil.which("ip") or shutil.which("ip", path=SYSTEM_TOOL_DIRS)
    if found is None:
        raise OSError(f"iproute2's ip is neither on PATH nor in {SYSTEM_TOOL_DIRS}")
    return found


def _ip(*args, namespace=None, check=True):
    command = [ip_tool(), *args] if namespace is None else in_namespace(namespace, ["ip", *args])
    return subprocess.run(command, capture_output=True, text=True, timeout=30, check=check)


def _forward_ipv4(namespace: str) -> None:
    """Switch IPv4 forwarding on inside ``namespace``: its /proc/sys is the namespace's own."""
    subprocess.run(in_namespace(namespace, ["/bin/sh", "-c",
                                            "echo 1 > /proc/sys/net/ipv4/ip_forward"]),
                   check=True, capture_output=True, timeout=30)


def namespaces_supported() -> str | None:
    """None if this process may create network namespaces, else why not."""
    name = f"sc_probe_{os.getpid()}"
    try:
        probe = subprocess.run(
            [ip_tool(), "netns", "add", name], capture_output=True, text=True, timeout=30
        )
    except (OSError, subprocess.TimeoutExpired) as error:
        return f"ip netns unavailable: {error}"
    if probe.returncode != 0:
        return f"the kernel or our privileges refuse network namespaces: {probe.stderr.strip()}"
    subprocess.run([ip_tool(), "netns", "del", name], capture_output=True, timeout=30)
    return None


@contextlib.contextmanager
def routed_hosts(count: int, prefix: str):
    """Yield [(namespace, address)] for ``count`` hosts; remove every namespace it made."""
    router = f"{prefix}_r"
    hosts = [(f"{prefix}_{i}", f"10.231.{i + 1}.2") for i in range(count)]
    made = []
    try:
        for namespace in [router, *(h for h, _ in hosts)]:
            _ip("netns", "add", namespace)
            made.append(namespace)
            _ip("link", "set", "lo", "up", namespace=namespace)
        _forward_ipv4(router)
        for i, (namespace, address) in enumerate(hosts):
            host_end, router_end = f"{prefix[:6]}h{i}", f"{prefix[:6]}r{i}"
            _ip(
                "link",
                "add",
                host_end,
                "netns",
                namespace,
                "type",
                "veth",
                "peer",
                "name",
                router_end,
                "netns",
                router,
            )
            _ip("addr", "add", f"{address}/24", "dev", host_end, namespace=namespace)
            _ip("addr", "add", f"10.231.{i + 1}.1/24", "dev", router_end, namespace=router)
            _ip("link", "set", host_end, "up", namespace=namespace)
            _ip("link", "set", router_end, "up", namespace=router)
            _ip("route", "add", "default", "via", f"10.231.{i + 1}.1", namespace=namespace)
        yield hosts
    finally:
        for namespace in made:  # deleting a namespace deletes the veth ends inside it
            subprocess.run([ip_tool(), "netns", "del", namespace], capture_output=True,
                           timeout=30)


def cut_link(prefix: str, index: int) -> None:
    """Take host ``index``'s link down at the router: its packets stop passing both ways."""
    _ip("link", "set", f"{prefix[:6]}r{index}", "down", namespace=f"{prefix}_r")


def in_namespace(namespace: str, argv: list[str]) -> list[str]:
    """Return the command that runs ``argv`` in ``namespace`` (``ip`` there is iproute2's)."""
    if argv[:1] == ["ip"]:
        argv = [ip_tool(), *argv[1:]]
    return [ip_tool(), "netns", "exec", namespace, *argv]
