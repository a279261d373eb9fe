"""``$RAY_ADDRESS`` checked before Ray is asked to join it.

``ray.init(address=...)`` on an address where no cluster answers retries for minutes (over 5 with
``RAY_ADDRESS=garbage:1``) before it gives up with a traceback. :func:`require_ray_address` refuses such
an address in one line, in a few seconds, before any run folder is made: it parses ``host:port`` (or
``ray://host:port``, Ray Client's) and opens a TCP connection to it with a short timeout.
"""

from __future__ import annotations

import os
import socket
import sys
import threading

from trajwp.errors import TrajwpError

RAY_ADDRESS_VARIABLE = "RAY_ADDRESS"
CONNECT_TIMEOUT_S = 3.0  # the name lookup and the TCP connection together
UNCHECKED = ("auto", "local")  # Ray's own words: the cluster this machine runs, or a new local one


def _parse(address: str, what: str) -> tuple[str, int]:
    """``host`` and ``port`` of ``host:port``, ``[v6]:port`` or ``ray://host:port``.

    Raises:
        TrajwpError: not of that form.
    """
    rest = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = rest.rstrip("/").rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise TrajwpError(
            f"{what}: {RAY_ADDRESS_VARIABLE}={address!r}: not a Ray cluster address (host:port, e.g. 10.0.0.5:6379, or "
            "ray://host:10001); unset it to start a local cluster"
        )
    return host, int(port)


def _connect(host: str, port: int, timeout: float) -> str | None:
    """None where a TCP connection to ``host:port`` opens within ``timeout`` seconds, else why not.
    The name lookup, which has no timeout of its own, runs in a thread that is given up on."""
    outcome: list[str | None] = []

    def attempt() -> None:
        try:
            with socket.create_connection((host, port), timeout=timeout):
                outcome.append(None)
        except OSError as exc:
            outcome.append(exc.strerror or str(exc) or type(exc).__name__)

    thread = threading.Thread(target=attempt, name="trajwp-ray-address", daemon=True)
    thread.start()
    thread.join(timeout + 0.5)
    return outcome[0] if outcome else f"no answer in {timeout:g} s"


def require_ray_address(what: str = "--ray", timeout: float = CONNECT_TIMEOUT_S) -> None:
    """Check ``$RAY_ADDRESS`` (when set, and Ray is not already initialised in this process): a Ray
    address that something on the network answers at.

    Raises:
        TrajwpError: an address that is not ``host:port``, or one where nothing answers (named, with
            ``what``, the option that asked for Ray).
    """
    address = os.environ.get(RAY_ADDRESS_VARIABLE, "").strip()
    if not address or address in UNCHECKED:
        return
    ray = sys.modules.get("ray")
    if ray is not None and getattr(ray, "is_initialized", lambda: False)():
        return  # ray_tasks uses Ray as it is
    host, port = _parse(address, what)
    reason = _connect(host, port, timeout)
    if reason is not None:
        raise TrajwpError(
            f"{what}: {RAY_ADDRESS_VARIABLE}={address}: no Ray cluster answers at {host}:{port} ({reason}); start "
            f"one there ('ray start --head') or unset {RAY_ADDRESS_VARIABLE} to run a local cluster"
        )
