"""A zygote shared by several workers (a run's): each forks on its own link, a link that
closes takes its code processes with it, and the zygote ends when its starter says so."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from capbench.isolation import zygote as zygote_module
from capbench.isolation.code_process import CodeProcess
from capbench.isolation.zygote import Zygote, ZygoteLink


def _parent_of(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def _gone(pid: int, within_s: float = 5.0) -> bool:
    """Whether `pid` has exited (a zombie counts: it runs nothing) within `within_s`."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except FileNotFoundError:
            return True
        if state in ("Z", "X"):
            return True
        time.sleep(0.02)
    return False


def _code_from(link: ZygoteLink, monkeypatch: pytest.MonkeyPatch) -> CodeProcess:
    """An episode's code process forked over `link`, as a worker of a run gets one."""
    monkeypatch.setattr(zygote_module, "_ZYGOTE", link)
    return CodeProcess({}, budget_s=10.0)


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="reads /proc (Linux)")
def test_two_links_share_a_zygote_and_a_closed_link_kills_its_code_processes(
    monkeypatch: pytest.MonkeyPatch
) -> None:
    shared = Zygote()
    first, second = ZygoteLink(shared.attach()), ZygoteLink(shared.attach())
    try:
        a = _code_from(first, monkeypatch)
        b = _code_from(second, monkeypatch)
        assert _parent_of(a.pid) == _parent_of(b.pid) == shared._process.pid
        for code in (a, b):
            assert code.run("x = 6 * 7", names=(), returns=["x"]).values == {"x": 42}
        first.close()  # its worker stopped (or died): its code process goes with it
        assert _gone(a.pid)
        assert b.run("y = 1 + 1", names=(), returns=["y"]).values == {"y": 2}
        again = _code_from(second, monkeypatch)  # the other link is served as before
        assert again.run("z = 3", names=(), returns=["z"]).values == {"z": 3}
        again.close()
    finally:
        second.close()
        shared.close()
    assert shared._process.returncode == 0  # told to stop, it ended cleanly and is reaped
    assert _gone(b.pid)


def test_only_the_starter_may_attach_a_link() -> None:
    """A link's `attach` (a worker's) is ignored and its descriptor closed: the zygote
    keeps serving that link's requests and no other socket is served."""
    import json
    import socket

    shared = Zygote()
    link_socket = shared.attach()
    link = ZygoteLink(link_socket)
    try:
        shared.fork({"checks": True}).close()  # waits for the warm-up
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        socket.send_fds(link_socket, [json.dumps({"op": "attach"}).encode()], [theirs.fileno()])
        theirs.close()
        ours.settimeout(5.0)
        assert ours.recv(16) == b""  # the zygote closed the descriptor it was sent
        link.fork({"checks": True}).close()
    finally:
        link.close()
        shared.close()
