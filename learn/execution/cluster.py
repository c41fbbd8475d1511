"""Where Ray work runs: a one-machine cluster, a running cluster, or a Ray client.

The commands that scale past one process (``octool reproduce --ray``, ``octool evaluate
--ray``, ``octool tune``) name a cluster by one string, ``--ray ADDRESS``:

``local``
    Start a one-machine Ray cluster inside this process, bound to 127.0.0.1 only, without
    the dashboard; it stops when the :class:`Cluster` is closed.
``auto``
    Connect to the running cluster this machine belongs to (``ray start --head`` on one
    node, ``ray start --address HEAD:6379`` on the others, as Ray documents), found through
    ``$RAY_ADDRESS`` or the address the last ``ray start`` on this machine recorded.
``ray://HOST:PORT``
    Connect through the Ray client (the head's client server listens on port 10001).

Every failure to get there is a :class:`ClusterError` with a one-line message (the CLI
prints it and exits with status 2): the ``cluster`` extra missing, an address of another
form, an address that does not answer within ``timeout`` seconds (checked with a TCP
connection first: Ray's own connection attempts to a dead head retry for minutes). A run
directory on a cluster must be a path every node reaches (:func:`check_out_dir`).

This module imports neither torch nor Ray at import time.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import sys
from pathlib import Path
from typing import Any

from octoolbox_learn.runfiles import first_line

CLUSTER_INSTALL = "pip install 'octoolbox[cluster]'"
ADDRESS_FORMS = "'local', 'auto' or 'ray://HOST:PORT'"
CLIENT_PORT = 10001  # the Ray client server's port on a head started by `ray start --head`
# Ray on Linux resolves 127.0.0.1 to the machine's routable address unless it is told that
# this is a single machine, which is what this variable (named for macOS and Windows) does
_SINGLE_MACHINE = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


class ClusterError(RuntimeError):
    """Ray is missing, or the cluster address is malformed or cannot be reached.

    The message is one line that says what was given and what to do.
    """


@dataclasses.dataclass(frozen=True)
class _Restore:
    """What ``local`` changed to keep Ray on 127.0.0.1, and puts back on close."""

    env: str | None
    constant: bool | None

    def __call__(self) -> None:
        if self.env is None:
            os.environ.pop(_SINGLE_MACHINE, None)
        else:
            os.environ[_SINGLE_MACHINE] = self.env
        if self.constant is not None:
            sys.modules["ray._private.ray_constants"].ENABLE_RAY_CLUSTER = self.constant


@dataclasses.dataclass(frozen=True)
class Cluster:
    """A connection to a Ray cluster, made by :func:`connect`; close it when done.

    Attributes
    ----------
    address : str
        The ``--ray`` address it was made from (``local``, ``auto`` or ``ray://HOST:PORT``).
    cpus, gpus : float
        The cluster's total CPUs and GPUs when it was connected (Ray's resource counts).
    nodes : int
        Live nodes when it was connected.
    """

    address: str
    cpus: float
    gpus: float
    nodes: int
    _restore: _Restore | None = dataclasses.field(default=None, repr=False)

    def close(self) -> None:
        """Disconnect (``local``: stop the cluster). Calling it twice is harmless."""
        import ray

        ray.shutdown()
        if self._restore is not None:
            self._restore()

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_address(address: str) -> str:
    """``address`` if it is ``local``, ``auto`` or ``ray://HOST:PORT``; else ClusterError."""
    if address in ("local", "auto"):
        return address
    if isinstance(address, str) and address.startswith("ray://"):
        host, sep, port = address[len("ray://"):].rpartition(":")
        if sep and host and port.isdigit() and 0 < int(port) < 65536:
            return address
        raise ClusterError(
            f"--ray {address!r}: a Ray client address is ray://HOST:PORT (the head's client "
            f"port is {CLIENT_PORT}); allowed: {ADDRESS_FORMS}"
        )
    raise ClusterError(f"--ray {address!r} is not a cluster address; allowed: {ADDRESS_FORMS}")


def check_out_dir(address: str, out: str | os.PathLike) -> Path:
    """The output directory ``out`` as an absolute path, checked for use with ``address``.

    With any address but ``local`` the work runs on other machines, which write their
    results under ``out`` themselves: it must be a shared filesystem path that every node
    reaches under the same name (as Ray Tune's ``storage_path``), so a relative path, which
    means a different directory on every node, is refused with :class:`ClusterError`.
    """
    check_address(address)
    path = Path(out)
    if address != "local" and not path.is_absolute():
        raise ClusterError(
            f"--out {str(out)!r} is relative: with --ray {address} every node writes there, so "
            f"give an absolute path on a filesystem all nodes share (e.g. an NFS mount)"
        )
    return path.absolute()


def task_resources(device: str) -> dict[str, float]:
    """What one training or evaluation piece asks of Ray: 1 CPU, and 1 GPU on ``cuda``."""
    if device not in ("cpu", "cuda"):
        raise ValueError(f"device must be 'cpu' or 'cuda'; got {device!r}")
    return {"num_cpus": 1.0, "num_gpus": 1.0 if device == "cuda" else 0.0}


def connect(
    address: str = "local",
    *,
    num_cpus: int | None = None,
    num_gpus: int | None = None,
    timeout: float = 5.0,
    object_store_mb: int = 512,
    log_to_driver: bool = False,
) -> Cluster:
    """Connect this process to the Ray cluster ``address`` (see the module docstring).

    Parameters
    ----------
    address : str
        ``"local"``, ``"auto"`` or ``"ray://HOST:PORT"``.
    num_cpus, num_gpus : int, optional
        ``local`` only: the CPUs and GPUs the one-machine cluster offers (default: what
        Ray detects); a cluster started elsewhere has its own.
    timeout : float
        Seconds to wait for the head's port (``auto``, ``ray://``) to accept a connection.
    object_store_mb : int
        ``local`` only: Ray's shared-memory object store [MiB] (the pieces exchange paths
        and small records, not arrays).
    log_to_driver : bool
        Forward the workers' output to this process.

    Returns
    -------
    Cluster
        Close it (or use it as a context manager) to disconnect; ``local`` then stops.

    Raises
    ------
    ClusterError
        Ray is not installed (the message names ``pip install 'octoolbox[cluster]'``),
        ``address`` has another form, no running cluster is found (``auto``), the head does
        not answer within ``timeout``, Ray refuses the connection, or this process is
        already connected.
    """
    address = check_address(address)
    if address != "local" and (num_cpus is not None or num_gpus is not None):
        raise ClusterError(
            f"--ray {address}: the CPUs and GPUs are the cluster's own; num_cpus/num_gpus "
            f"apply to --ray local only"
        )
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no reports to the Ray project
    ray = import_ray()
    if ray.is_initialized():
        raise ClusterError("this process is already connected to a Ray cluster; close it first")
    options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": log_to_driver,
                               "logging_level": "warning"}
    restore = None
    if address == "local":
        # Ray reads the variable when imported (this process: the constant; the processes it
        # starts: the variable)
        constants = sys.modules["ray._private.ray_constants"]
        restore = _Restore(os.environ.get(_SINGLE_MACHINE), constants.ENABLE_RAY_CLUSTER)
        os.environ[_SINGLE_MACHINE] = "0"
        constants.ENABLE_RAY_CLUSTER = False
        options.update(address="local", num_cpus=num_cpus, num_gpus=num_gpus,
                       object_store_memory=object_store_mb * 2**20)
    elif address == "auto":
        options["address"] = _reachable(_auto_address(), timeout)
    else:
        _reachable(address[len("ray://"):], timeout)
        options = {"address": address, "log_to_driver": log_to_driver,
                   "logging_level": "warning"}
    try:
        ray.init(**options)
    except Exception as exc:  # noqa: BLE001 - Ray raises many kinds; the first line says why
        if restore is not None:
            restore()
        raise ClusterError(f"--ray {address}: Ray could not connect: {first_line(exc)}") from None
    resources = ray.cluster_resources()
    nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
    return Cluster(address, float(resources.get("CPU", 0.0)), float(resources.get("GPU", 0.0)),
                   nodes, restore)


def node_name() -> str:
    """The address of the Ray node this code runs on (its host name outside Ray)."""
    ray = sys.modules.get("ray")
    if ray is not None and ray.is_initialized():
        return str(ray.util.get_node_ip_address())
    return socket.gethostname()


def import_ray() -> Any:
    """The ``ray`` module, or :class:`ClusterError` naming the extra that installs it."""
    try:
        import ray
    except ImportError as exc:
        if (exc.name or "").split(".")[0] != "ray":
            raise
        raise ClusterError(f"--ray needs Ray, which is not installed: {CLUSTER_INSTALL}") from None
    return ray


# ============================================================================ helpers
def _auto_address() -> str:
    """The GCS address ``ray.init(address="auto")`` would use, as ``HOST:PORT``."""
    from ray._private.services import canonicalize_bootstrap_address_or_die

    try:
        return str(canonicalize_bootstrap_address_or_die("auto"))
    except (ConnectionError, ValueError) as exc:
        raise ClusterError(
            f"--ray auto: no running Ray cluster found ({first_line(exc)}); start one with "
            f"`ray start --head` or set $RAY_ADDRESS, or use --ray local"
        ) from None


def _reachable(host_port: str, timeout: float) -> str:
    """``host_port`` if a TCP connection to it succeeds within ``timeout`` s, else ClusterError."""
    host, _, port = host_port.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except (OSError, ValueError) as exc:
        raise ClusterError(
            f"--ray: cannot reach the Ray cluster at {host_port} within {timeout:g} s "
            f"({first_line(exc)}); is its head running and the port open?"
        ) from None
    return host_port
