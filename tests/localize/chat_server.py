"""Stand-in VLMs for tests (stdlib only): a scripted chat-completions server on 127.0.0.1,
and ``CountingVlm``, a client with a fixed answer.

Each POST to ``/v1/chat/completions`` pops the next scripted ``Reply`` (the last one repeats)
and records the JSON request body, so tests can check what the client sent.
"""

from __future__ import annotations

import dataclasses
import http.server
import json
import threading
import time


@dataclasses.dataclass
class Reply:
    content: str | None = None  # assistant message text (status 200)
    status: int = 200
    body: str | None = None  # raw body instead of a completion (errors)
    headers: dict[str, str] = dataclasses.field(default_factory=dict)
    delay_s: float = 0.0  # sleep before answering (hang simulation)


def completion(content: str, model: str = "test-model") -> str:
    return json.dumps(
        {
            "id": "chatcmpl-test",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": model,
            "choices": [
                {
                    "index": 0,
                    "message": {"role": "assistant", "content": content},
                    "finish_reason": "stop",
                }
            ],
            "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2},
        }
    )


class ChatServer:
    def __init__(self, replies: list[Reply]):
        self.replies = list(replies)
        self.requests: list[dict] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args):  # keep test output clean
                pass

            def do_POST(self):
                length = int(self.headers.get("content-length", 0))
                raw = self.rfile.read(length)
                with server._lock:
                    server.requests.append(json.loads(raw or b"{}"))
                    reply = server.replies.pop(0) if len(server.replies) > 1 else server.replies[0]
                if reply.delay_s and server._stop.wait(reply.delay_s):
                    return
                if self.path.rstrip("/") != "/v1/chat/completions":
                    reply = Reply(status=404, body=json.dumps({"error": {"message": "no route"}}))
                body = reply.body if reply.body is not None else completion(reply.content or "")
                data = body.encode()
                try:
                    self.send_response(reply.status)
                    self.send_header("content-type", "application/json")
                    self.send_header("content-length", str(len(data)))
                    for k, v in reply.headers.items():
                        self.send_header(k, v)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout tests)

        self._httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        self._thread = threading.Thread(target=self._httpd.serve_forever, daemon=True)

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self._httpd.server_address[1]}/v1"

    def __enter__(self) -> ChatServer:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5)


def error_body(message: str, code: int) -> str:
    return json.dumps({"error": {"message": message, "type": "test", "code": code}})


class CountingVlm:
    """A stand-in VLM with a fixed answer (the localizer, not the VLM, is under test)."""

    def __init__(self, proposal=None, error=None):
        self.proposal, self.error, self.calls = proposal, error, 0

    def propose(self, image, instruction):
        self.calls += 1
        if self.error is not None:
            raise self.error
        return self.proposal
