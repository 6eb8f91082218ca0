"""How worker processes reach the run's gateway: a Unix socket and a forwarding backend.

`GatewayServer` runs in the runner process. It listens on a socket in a private
directory (mode 0700) and checks every connection with a random key (HMAC challenge, from
`multiprocessing.connection`); each connection gets its own thread. Messages are JSON
(`send_bytes`), never pickles: a worker runs model-written code, and nothing it sends
should be able to run code in the process that holds the provider key.

`GatewayClient` is the `LLMBackend` a local worker's episodes use (under Ray, the same
messages go to the gateway actor instead: `capbench.run.executors.ray_cluster`). Each thread
keeps its own connection, so the episodes of one worker wait on the model side by side. A failure
comes back as the same `LLMError` subclass it was in the gateway (`BudgetExhausted`,
`ReplayMissError`, ...); its message was redacted there.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import tempfile
import threading
from dataclasses import dataclass
from multiprocessing import AuthenticationError
from multiprocessing.connection import Client, Connection, Listener
from pathlib import Path
from typing import Any

import capbench.core.errors as errors
from capbench.core.errors import LLMError
from capbench.llm.base import CallKey, LLMBackend, LLMRequest, LLMResponse
from capbench.llm.secrets import redact


@dataclass(frozen=True)
class GatewayAddress:
    """Where a worker finds the gateway: socket path, connection key, the backend's name."""

    path: str
    authkey: bytes
    name: str


def _error_class(name: str) -> type[LLMError]:
    found = getattr(errors, name, None)
    if isinstance(found, type) and issubclass(found, LLMError):
        return found
    return LLMError


def request_message(request: LLMRequest, key: CallKey) -> dict[str, Any]:
    """A call as it travels to the gateway (plain JSON)."""
    return {"request": request.model_dump(mode="json"), "episode_id": key.episode_id,
            "ordinal": key.ordinal}


def answer(backend: LLMBackend, message: Any) -> dict[str, Any]:
    """The gateway's reply to one `request_message`: the response, or the error's class
    name and (redacted) message. Never raises."""
    try:
        request = LLMRequest.model_validate(message["request"])
        key = CallKey(str(message["episode_id"]), int(message["ordinal"]))
    except (KeyError, TypeError, ValueError) as exc:
        return {"error": "LLMError", "message": f"malformed gateway request: {exc}"}
    try:
        response = backend.complete(request, key)
    except LLMError as exc:
        return {"error": type(exc).__name__, "message": redact(str(exc))}
    except Exception as exc:  # noqa: BLE001 (a gateway bug must reach the episode's record)
        return {"error": "LLMError",
                "message": redact(f"the LLM gateway failed: {type(exc).__name__}: {exc}")}
    return {"response": response.model_dump(mode="json")}


def decode_reply(reply: dict[str, Any]) -> LLMResponse:
    """The response in a gateway reply, or its error raised as the same `LLMError` class."""
    if "error" in reply:
        raise _error_class(str(reply["error"]))(str(reply["message"]))
    return LLMResponse.model_validate(reply["response"])


class GatewayServer:
    """Serves `backend` (the gateway) to worker processes until `close()`."""

    def __init__(self, backend: LLMBackend) -> None:
        self.backend = backend
        self._dir = tempfile.mkdtemp(prefix="capbench-gateway-")
        os.chmod(self._dir, 0o700)
        authkey = secrets.token_bytes(32)
        path = str(Path(self._dir) / "gateway.sock")
        self._listener = Listener(path, family="AF_UNIX", authkey=authkey)
        self.address = GatewayAddress(path=path, authkey=authkey, name=backend.name)
        self._connections: list[Connection] = []
        self._lock = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._accept, name="gateway-accept", daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        while not self._closed:
            try:
                conn = self._listener.accept()
            except (OSError, EOFError, AuthenticationError):  # closed, or a wrong key
                continue
            with self._lock:
                if self._closed:
                    conn.close()
                    return
                self._connections.append(conn)
            threading.Thread(target=self._serve, args=(conn,), name="gateway-conn",
                             daemon=True).start()

    def _serve(self, conn: Connection) -> None:
        with contextlib.closing(conn):
            while True:
                try:
                    message = json.loads(conn.recv_bytes())
                except (EOFError, OSError, ValueError):
                    return
                reply = self._answer(message)
                try:
                    conn.send_bytes(json.dumps(reply).encode())
                except OSError:
                    return

    def _answer(self, message: Any) -> dict[str, Any]:
        return answer(self.backend, message)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            connections, self._connections = self._connections, []
        with contextlib.suppress(OSError):
            self._listener.close()
        for conn in connections:
            with contextlib.suppress(OSError):
                conn.close()
        shutil.rmtree(self._dir, ignore_errors=True)


class GatewayClient:
    """An `LLMBackend` that forwards each call to the run's gateway."""

    def __init__(self, address: GatewayAddress) -> None:
        self.address = address
        self.name = address.name
        self._local = threading.local()

    def _connection(self) -> Connection:
        conn: Connection | None = getattr(self._local, "conn", None)
        if conn is None:
            try:
                conn = Client(self.address.path, family="AF_UNIX", authkey=self.address.authkey)
            except (OSError, EOFError, AuthenticationError) as exc:
                raise LLMError(f"cannot reach the run's LLM gateway: {exc}") from None
            self._local.conn = conn
        return conn

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        conn = self._connection()
        try:
            conn.send_bytes(json.dumps(request_message(request, key)).encode())
            reply = json.loads(conn.recv_bytes())
        except (EOFError, OSError) as exc:
            self._local.conn = None
            raise LLMError(f"lost the connection to the run's LLM gateway: {exc}") from None
        return decode_reply(reply)
