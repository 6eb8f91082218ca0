"""A local OpenAI-compatible server that answers every chat completion after a set latency.

For `capbench bench llm`: `python -m capbench.bench.fake_provider LATENCY_S` listens on
127.0.0.1 (a free port, printed on its first stdout line) and answers each
`/v1/chat/completions` with a one-line program in a fenced block, the shape a `cot`
answer takes, so an episode makes one call and no robot action: what is measured is the
runner and the gateway, not the model or the simulator. It runs in its own process so
that it takes no CPU from the process being measured. `GET /v1/models` answers too (the
run's preflight asks it).
"""

from __future__ import annotations

import json
import sys
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

ANSWER = "The instruction needs no motion.\n```python\nsay('done')\n```"


def _body(model: str) -> bytes:
    return json.dumps({
        "id": "chatcmpl-bench", "object": "chat.completion", "created": 0, "model": model,
        "choices": [{"index": 0, "finish_reason": "stop",
                     "message": {"role": "assistant", "content": ANSWER}}],
        "usage": {"prompt_tokens": 500, "completion_tokens": 20, "total_tokens": 520},
    }).encode()


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    request_queue_size = 1024  # 64 episodes connect at once


def serve(latency_s: float) -> None:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"
        # The headers and the body go out in two writes; with Nagle's algorithm the body
        # waits for the client's delayed ACK, about 40 ms on top of `latency_s`.
        disable_nagle_algorithm = True

        def _send(self, payload: bytes) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(payload)))
            self.end_headers()
            self.wfile.write(payload)

        def do_GET(self) -> None:  # noqa: N802 (http.server's naming)
            self._send(b'{"object": "list", "data": []}')

        def do_POST(self) -> None:  # noqa: N802
            length = int(self.headers.get("Content-Length", "0"))
            request = json.loads(self.rfile.read(length) or b"{}")
            time.sleep(latency_s)
            self._send(_body(str(request.get("model", "fake"))))

        def log_message(self, format: str, *args: object) -> None:  # noqa: A002
            """Silent."""

    server = _Server(("127.0.0.1", 0), Handler)
    print(server.server_address[1], flush=True)
    server.serve_forever(poll_interval=0.1)


if __name__ == "__main__":
    serve(float(sys.argv[1]))
