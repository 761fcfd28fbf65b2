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
import subprocess


def _ip(*args, namespace=None, check=True):
    command = (
        ["ip", *args] if namespace is None else ["ip", "netns", "exec", namespace, "ip", *args]
    )
    return subprocess.run(command, capture_output=True, text=True, timeout=30, check=check)


def namespaces_supported() -> str | None:
    """None if this process may create network namespaces, else why not."""
    name = f"sc_probe_{os.getpid()}"
    try:
        probe = subprocess.run(
            ["ip", "netns", "add", name], capture_output=True, text=True, timeout=30
        )
    except (OSError, subprocess.TimeoutExpired) as error:
        return f"ip netns unavailable: {error}"
    if probe.returncode != 0:
        return f"the kernel or our privileges refuse network namespaces: {probe.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)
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
        subprocess.run(["ip", "netns", "exec", router, "sysctl", "-qw", "net.ipv4.ip_forward=1"],
                       check=True, capture_output=True, timeout=30)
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
            subprocess.run(["ip", "netns", "del", namespace], capture_output=True, timeout=30)


def cut_link(prefix: str, index: int) -> None:
    """Take host ``index``'s link down at the router: its packets stop passing both ways."""
    _ip("link", "set", f"{prefix[:6]}r{index}", "down", namespace=f"{prefix}_r")


def in_namespace(namespace: str, argv: list[str]) -> list[str]:
    return ["ip", "netns", "exec", namespace, *argv]
