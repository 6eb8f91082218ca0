"""The zygote: a warm, empty Python that forks one code process per episode.

A worker starts one zygote (`python -m capbench.isolation.zygote`) with an allowlisted
environment, so it never holds a key, a simulator, an LLM client or a prompt: it imports
numpy, shapely and the code-process modules, runs warm-up programs so their lazy imports
are done (after confinement a code process cannot open a file), builds the seccomp filter,
enters a network namespace of its own where it may (its code processes share it), then
waits. For each request it hands over a code process: one it forked while the
previous episode ran (a spare, never used before) when the settings match, else a new
one. A code process closes every descriptor but its socket, confines itself
(`capbench.isolation.confine`) and serves that socket (`capbench.isolation.child`). The zygote
answers with the worker's end of the socket, the pid and, on Linux, a pidfd the worker
kills it by. Never `os.fork()` from a worker itself: it has threads and a
PyBullet client; forking this small single-threaded process costs about a millisecond.

A run on local workers shares one zygote (docs/sandbox.md): the runner starts it
(`start_shared`) and gives each worker a link of its own (`Zygote.attach`: a socket the
zygote serves beside its control socket), so a second worker pays no zygote start-up and
warm-up (about 0.16 s of CPU, docs/scale.md). The zygote hands each code process over on
the link that asked for it and kills the ones it handed over on a link that closes (its
worker stopped or died), as they died with their worker's own zygote before. A worker whose shared
zygote has gone starts one of its own (`fork`). Ray hosts, `try` and `chat` start their
own (`zygote()`).

The zygote reaps every code process it forked (`waitpid` on SIGCHLD, and all of them
when it ends), so their CPU time is added to its usage and, once its starter reaps the
zygote (`Zygote.close`: the worker, or the runner for a shared one), to the runner's
(`RUSAGE_CHILDREN`): a process the kernel reaps on its own (SIGCHLD ignored) is counted
by nobody.
"""

from __future__ import annotations

import contextlib
import gc
import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
from dataclasses import dataclass
from typing import Any

_CONTROL_FD_ENV = "CAPBENCH_ZYGOTE_FD"
_MAX_REQUEST = 65536
_PR_SET_PDEATHSIG = 1
_PR_SET_DUMPABLE = 4
_READY_TIMEOUT_S = 60.0
# The worker's last request: a datagram socket shows no end-of-file when its peer closes.
_STOP = {"op": "stop"}
# The runner's request to serve a worker's link too (the link's descriptor comes with it).
_ATTACH = {"op": "attach"}


def _warm() -> None:
    from capbench.isolation import check, child, safe_shapely, wire  # noqa: F401  (to be warm)

    for program in (child.WARM_UP, safe_shapely.WARM_UP):
        result = check.execute(program, {"np": sys.modules["numpy"]})
        if result.status != "completed":
            raise RuntimeError(f"the zygote's warm-up failed: {result.error}")
    import pyseccomp  # noqa: F401  (optional; confine reports it missing)


def main() -> None:
    """The zygote process: warm up, then fork a code process per request."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    control = socket.socket(fileno=int(os.environ.pop(_CONTROL_FD_ENV)))
    with contextlib.suppress(ImportError):
        _warm()
    from capbench.isolation import confine

    seccomp = confine.SeccompFilter()
    host_network = confine.enter_network_namespace()
    devnull = os.open(os.devnull, os.O_RDWR)
    children: set[int] = set()
    signal.signal(signal.SIGCHLD, lambda *_: _reap(children))
    # Everything loaded so far is permanent: a code process's garbage collector then never
    # walks (and so never copies) the zygote's objects.
    gc.freeze()
    control.send(json.dumps({"op": "ready"}).encode())  # seccomp.error goes in each hello
    try:
        _serve(control, devnull, seccomp, host_network, children)
    finally:
        _end_children(children)


def _serve(control: socket.socket, devnull: int, seccomp: Any, host_network: int | None,
           children: set[int]) -> None:
    """Hand over a code process per request, on the socket that asked, until the control
    socket closes or says stop. Requests come on the control socket (a worker's own
    zygote) or on the links its starter attached there (a run's shared zygote)."""
    links: dict[socket.socket, set[int]] = {control: set()}  # -> the pids handed over on it
    spare: _Spare | None = None
    try:
        while True:
            for link in select.select(list(links), [], [])[0]:
                if link not in links:  # ended earlier in this round
                    continue
                try:
                    data, fds, _flags, _addr = socket.recv_fds(link, _MAX_REQUEST, 1)
                except OSError:
                    data, fds = b"", []
                request = json.loads(data) if data else _STOP
                if request == _ATTACH:  # the starter's alone; else its descriptor is refused
                    if link is control and fds:
                        links[socket.socket(fileno=fds.pop())] = set()
                    for fd in fds:
                        os.close(fd)
                    continue
                for fd in fds:  # descriptors come with an attach only
                    os.close(fd)
                if request == _STOP:
                    if link is control:
                        return
                    _end_link(link, links.pop(link), children)
                    continue
                if spare is not None and (spare.request != request or not _alive(spare.pid)):
                    spare.discard()
                    spare = None
                handed = spare or _Spare.fork(request, devnull, seccomp, host_network, children)
                links[link].add(handed.pid)
                if not _hand_over(link, handed):
                    _end_link(link, links.pop(link), children)
                # The next episode's process starts now, while this one runs: ready when
                # asked.
                spare = _Spare.fork(request, devnull, seccomp, host_network, children)
    finally:
        if spare is not None:
            spare.discard()


def _hand_over(link: socket.socket, handed: _Spare) -> bool:
    """Send the code process's socket and pidfd to its worker; False if the link is gone."""
    pidfds = _pidfd(handed.pid)
    try:
        socket.send_fds(link, [json.dumps({"pid": handed.pid}).encode()],
                        [handed.channel.fileno(), *pidfds])
        return True
    except OSError:
        return False
    finally:
        handed.channel.close()
        for fd in pidfds:
            os.close(fd)


def _end_link(link: socket.socket, handed: set[int], children: set[int]) -> None:
    """A worker's link closed (it stopped, or died): kill the code processes handed over
    on it that still run, as they died with the worker's own zygote."""
    link.close()
    for pid in handed & children:  # a reaped pid may be reused: only our live children
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


def _reap(children: set[int]) -> None:
    """Collect every code process that has exited (the SIGCHLD handler)."""
    for pid in list(children):
        with contextlib.suppress(ChildProcessError):
            if os.waitpid(pid, os.WNOHANG)[0] == 0:
                continue
        children.discard(pid)


def _end_children(children: set[int]) -> None:
    """Kill and reap the code processes still alive as the zygote ends (the spare, or one
    its worker left behind), so their CPU is counted too."""
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    for pid in list(children):
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(ChildProcessError):
            os.waitpid(pid, 0)
    children.clear()


@dataclass
class _Spare:
    """A code process forked and confined ahead of its episode, waiting for its worker."""

    pid: int
    channel: socket.socket  # the worker's end, handed over with the process
    request: dict[str, Any]

    @classmethod
    def fork(cls, request: dict[str, Any], devnull: int, seccomp: Any,
             host_network: int | None, children: set[int]) -> _Spare:
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        pid = os.fork()
        if pid == 0:
            _code_process(theirs.fileno(), devnull, seccomp, request, host_network)
        children.add(pid)
        theirs.close()
        return cls(pid=pid, channel=ours, request=request)

    def discard(self) -> None:
        self.channel.close()  # it reads EOF and exits
        with contextlib.suppress(OSError):
            os.kill(self.pid, signal.SIGKILL)


def _alive(pid: int) -> bool:
    """Whether our child `pid` still runs (a zombie does not: it is reaped here)."""
    try:
        return os.waitpid(pid, os.WNOHANG)[0] == 0
    except ChildProcessError:  # reaped already
        return False


def _code_process(channel_fd: int, devnull: int, seccomp: Any,
                  request: dict[str, Any], host_network: int | None) -> None:
    """In the forked process: drop every descriptor, confine, serve. Never returns.

    `host_network` is set when the zygote entered a network namespace of its own (a
    descriptor of the one it left): this process shares the zygote's, or goes back to the
    host's when a test turns namespaces off. Else it enters one with its user namespace.
    """
    from capbench.isolation import child, confine

    try:
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        _die_with_parent()  # the zygote: it dies with its worker
        wanted = bool(request.get("namespaces", True))
        if host_network is not None and not wanted:
            confine.leave_network_namespace(host_network)
        for fd in (0, 1, 2):
            os.dup2(devnull, fd)
        keep = sorted({0, 1, 2, channel_fd})  # the host network's descriptor goes too
        for low, high in zip(keep, [*keep[1:], 1 << 16], strict=False):
            os.closerange(low + 1, high)
        channel = socket.socket(fileno=channel_fd)
        user, note = (confine.enter_namespaces(network=host_network is None) if wanted
                      else (False, "namespaces off"))
        rlimits = confine.apply_rlimits(int(request.get("cpu_s", 60)))
        held = seccomp.load() if request.get("seccomp", True) else False
        network = user if host_network is None else wanted
        layers = confine.Layers(seccomp=held, rlimits=rlimits, user_namespace=user,
                                network_namespace=network,
                                note="; ".join(n for n in (note, seccomp.error) if n))
        child.run_child(channel, checks=bool(request.get("checks", True)),
                        hello={"layers": layers.as_dict(), "pid": os.getpid()})
    finally:
        os._exit(70)


def _pidfd(pid: int) -> list[int]:
    try:
        return [os.pidfd_open(pid)]
    except (AttributeError, OSError):  # not Linux, or it already exited
        return []


def _die_with_parent() -> None:
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


@dataclass(frozen=True)
class Forked:
    """A code process the zygote started: its pid, a pidfd (Linux) and the worker's socket."""

    pid: int
    pidfd: int | None
    sock: socket.socket

    def kill(self) -> None:
        try:
            if self.pidfd is not None:
                signal.pidfd_send_signal(self.pidfd, signal.SIGKILL)
            else:
                os.kill(self.pid, signal.SIGKILL)
        except (ProcessLookupError, OSError):
            pass

    def close(self) -> None:
        self.kill()
        self.sock.close()
        if self.pidfd is not None:
            with contextlib.suppress(OSError):
                os.close(self.pidfd)


class ZygoteGone(RuntimeError):
    """The zygote did not answer a request: it has exited."""


class Zygote:
    """The starter's handle on its zygote; `fork` is safe to call from many threads."""

    def __init__(self) -> None:
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        from capbench.core.interpreter import CAPBENCH_ROOT, module_command
        from capbench.isolation.confine import child_environment

        path = os.pathsep.join([CAPBENCH_ROOT, *filter(None, [os.environ.get("PYTHONPATH")])])
        env = child_environment(os.environ, path)
        env[_CONTROL_FD_ENV] = str(theirs.fileno())
        self._process = subprocess.Popen(
            module_command("capbench.isolation.zygote"), env=env,
            pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd="/",
        )
        theirs.close()
        self._control = ours
        self._lock = threading.Lock()
        self._ready = False

    def _await_ready(self) -> None:
        """Wait for the zygote's warm-up (it runs while the caller goes on after start)."""
        self._control.settimeout(_READY_TIMEOUT_S)
        try:
            ready = json.loads(self._control.recv(_MAX_REQUEST) or b"{}")
        except (OSError, ValueError):
            ready = {}
        if ready.get("op") != "ready":
            self._process.kill()
            _, err = self._process.communicate()
            last = (err or b"").decode(errors="replace").strip().splitlines()[-1:] or ["-"]
            raise RuntimeError(f"the code-process zygote did not start ({last[0]}); check "
                               "that `python -m capbench.isolation.zygote` can import capbench")
        self._control.settimeout(None)
        self._ready = True

    def fork(self, request: dict[str, Any]) -> Forked:
        """A new code process serving the returned socket (the zygote's spare if it fits)."""
        with self._lock:
            if not self._ready:
                self._await_ready()
            return _request(self._control, request)

    def attach(self) -> socket.socket:
        """A new link to this zygote, for one worker: it forks on the link as on a
        zygote of its own (`ZygoteLink`). The caller hands the socket on and closes it."""
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            with self._lock:
                socket.send_fds(self._control, [json.dumps(_ATTACH).encode()],
                                [theirs.fileno()])
        except OSError as exc:
            ours.close()
            raise ZygoteGone("the code-process zygote has gone") from exc
        finally:
            theirs.close()
        return ours

    def alive(self) -> bool:
        return self._process.poll() is None

    def close(self, timeout_s: float = 5.0) -> None:
        """End the zygote and reap it: told to stop, it kills and reaps its code
        processes and exits, so their CPU reaches this process's `RUSAGE_CHILDREN`; one
        still running after `timeout_s` (0: at once) is killed."""
        with self._lock, contextlib.suppress(OSError):
            self._control.send(json.dumps(_STOP).encode())
        self._control.close()
        try:
            self._process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()


class ZygoteLink:
    """A worker's link to its run's shared zygote: forks like a zygote of its own."""

    def __init__(self, link: socket.socket) -> None:
        self._link = link
        self._lock = threading.Lock()
        self._gone = False

    def fork(self, request: dict[str, Any]) -> Forked:
        with self._lock:
            try:
                return _request(self._link, request)
            except ZygoteGone:
                self._gone = True
                raise

    def alive(self) -> bool:
        return not self._gone

    def close(self) -> None:
        """Say stop (the zygote kills what it handed over here); the runner reaps it."""
        with self._lock, contextlib.suppress(OSError):
            self._link.send(json.dumps(_STOP).encode())
        self._link.close()


def _request(control: socket.socket, request: dict[str, Any]) -> Forked:
    """Ask for a code process on `control` (the lock held) and take it over."""
    try:
        control.send(json.dumps(request).encode())
        data, fds, _flags, _addr = socket.recv_fds(control, _MAX_REQUEST, 2)
    except OSError as exc:
        raise ZygoteGone("the code-process zygote has gone") from exc
    if not data or not fds:
        for fd in fds:
            os.close(fd)
        raise ZygoteGone("the code-process zygote has gone")
    return Forked(pid=int(json.loads(data)["pid"]), pidfd=fds[1] if len(fds) > 1 else None,
                  sock=socket.socket(fileno=fds[0]))


_ZYGOTE: Zygote | ZygoteLink | None = None
_ZYGOTE_LOCK = threading.Lock()


def zygote() -> Zygote | ZygoteLink:
    """This process's zygote (or its link to the run's), started on first use, and again
    (a zygote of its own) if it has gone."""
    global _ZYGOTE
    with _ZYGOTE_LOCK:
        if _ZYGOTE is None or not _ZYGOTE.alive():
            _make_undumpable()
            _ZYGOTE = Zygote()
        return _ZYGOTE


def fork(request: dict[str, Any]) -> Forked:
    """A code process from this process's zygote; if that zygote has gone (a shared one
    its runner lost, or one of its own that died), from a new one of this process's own,
    so the episode that asked does not fail for it."""
    try:
        return zygote().fork(request)
    except ZygoteGone:
        return zygote().fork(request)


def use_link(fd: int) -> None:
    """Make this process (a worker) fork from its run's shared zygote, over the link `fd`."""
    global _ZYGOTE
    with _ZYGOTE_LOCK:
        _make_undumpable()
        _ZYGOTE = ZygoteLink(socket.socket(fileno=fd))


def start_shared() -> Zygote:
    """A zygote for a run's local workers, started by the runner; each worker gets a link
    (`Zygote.attach`). The runner hosts no simulator, but it holds the key: it is made
    non-dumpable like a worker."""
    _make_undumpable()
    return Zygote()


def close_zygote() -> None:
    """End and reap this process's zygote, if it has one (a worker, as it stops)."""
    global _ZYGOTE
    with _ZYGOTE_LOCK:
        if _ZYGOTE is not None:
            _ZYGOTE.close()
            _ZYGOTE = None


def zygote_running() -> bool:
    """Whether this process has a live zygote (or link) already."""
    return _ZYGOTE is not None and _ZYGOTE.alive()


def _make_undumpable() -> None:
    """Mark the process that hosts the simulator non-dumpable (Linux).

    Then only a process with CAP_SYS_PTRACE over the host may open its /proc/<pid>/mem or
    attach to it; a code process, in its own user namespace, has no such capability.
    """
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None).prctl(_PR_SET_DUMPABLE, 0)


if __name__ == "__main__":
    main()
    # Its code processes are reaped (their CPU is in this process's usage): nothing is
    # left to finalize, and tearing down numpy and shapely would hold up its worker's exit.
    sys.stderr.flush()
    os._exit(0)
