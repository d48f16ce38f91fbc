"""The real-robot proxy against hostile replies: deep nesting, a reply that drips in, a pose
that never comes whole. Each must fail the robot (the run goes on) and stop in time.

A small HTTP server sits between the proxy and an emulator: it forwards every request
and replaces the replies of the endpoints a test names.
"""

from __future__ import annotations

import http.client
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import urlsplit

import pytest

from swarmsearch_env.backends import RealRobotProxy
from swarmsearch_env.backends.emulator import Emulator
from swarmsearch_env.backends.rest import MalformedReply, RobotinoClient, RobotUnreachable
from swarmsearch_env.scenario import get_scenario

SCENARIO = "paper-interaction-4"
START = get_scenario(SCENARIO).robots[0].pose

# a reply: the handler writes it itself (status line, headers, body as it likes)
Reply = Callable[[BaseHTTPRequestHandler], None]


def deep_nesting(handler: BaseHTTPRequestHandler) -> None:
    body = b"[" * 3000
    handler.send_response(200)
    handler.send_header("Content-Length", str(len(body)))
    handler.end_headers()
    handler.wfile.write(body)


def dripping(handler: BaseHTTPRequestHandler) -> None:
    """A valid reply, one byte every 0.2 s: under the 0.25 s socket timeout each time."""
    body = b"[0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3]"
    handler.send_response(200)
    handler.send_header("Content-Length", str(len(body)))
    handler.end_headers()
    handler.wfile.flush()
    try:
        for k in range(len(body)):
            handler.wfile.write(body[k:k + 1])
            handler.wfile.flush()
            time.sleep(0.2)
    except OSError:  # the client gave up: good
        pass


def cut_short(handler: BaseHTTPRequestHandler) -> None:
    """A Content-Length of 100 and 20 bytes of a body, then the connection closes."""
    handler.send_response(200)
    handler.send_header("Content-Length", "100")
    handler.send_header("Connection", "close")
    handler.end_headers()
    handler.wfile.write(b"[0.0, 0.0, 0.0, 0.0,")
    handler.close_connection = True


@contextmanager
def hostile(upstream: str, rules: dict[str, Reply]) -> Iterator[str]:
    """A server forwarding to ``upstream``, replacing the replies of the paths in ``rules``."""
    target = urlsplit(upstream)

    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, *args: object) -> None:
            pass

        def _forward(self) -> None:
            path = self.path.split("?")[0]
            length = int(self.headers.get("Content-Length") or 0)
            body = self.rfile.read(length) if length else None
            if path in rules:
                rules[path](self)
                return
            conn = http.client.HTTPConnection(target.hostname, target.port, timeout=5)
            conn.request(self.command, self.path, body, {"Content-Type": "application/json"})
            reply = conn.getresponse()
            data = reply.read()
            conn.close()
            self.send_response(reply.status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        do_GET = do_POST = do_PUT = _forward

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def wait_for(condition: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return condition()


def test_deeply_nested_json_is_a_malformed_reply_not_a_crash() -> None:
    with Emulator(SCENARIO, ["robot_1"]) as emu, \
            hostile(emu.urls["robot_1"], {"/data/odometry": deep_nesting}) as url:
        client = RobotinoClient(url, pose_url=emu.urls["robot_1"])
        with pytest.raises(MalformedReply, match="not JSON"):
            client.odometry()
        client.close()
        proxy = RealRobotProxy("robot_1", url, START, fail_after=0.5,
                               pose_url=emu.urls["robot_1"])
        with proxy:  # real time: the thread must live on and fail the robot
            assert wait_for(lambda: proxy.failed, 5.0)
        assert "no valid" in proxy.failure
        lockstep = RealRobotProxy("robot_1", url, START, fail_after=0.5,
                                  pose_url=emu.urls["robot_1"])
        assert lockstep.poll() is False  # lockstep: a bad round, not an exception
        lockstep.client.close()


def test_a_reply_that_drips_in_is_cut_off_and_stop_returns_at_once() -> None:
    with Emulator(SCENARIO, ["robot_1"]) as emu, \
            hostile(emu.urls["robot_1"], {"/data/distancesensorarray": dripping}) as url:
        client = RobotinoClient(url, pose_url=emu.urls["robot_1"])
        started = time.monotonic()
        with pytest.raises(RobotUnreachable, match="no whole reply"):
            client.distances()
        assert time.monotonic() - started < 2.0  # 4 socket timeouts of 0.25 s, not 9 s
        client.close()
        proxy = RealRobotProxy("robot_1", url, START, fail_after=0.5,
                               pose_url=emu.urls["robot_1"])
        proxy.start()
        assert wait_for(lambda: proxy.failed, 10.0)
        assert "stopped answering" in proxy.failure
        started = time.monotonic()
        proxy.stop()
        assert time.monotonic() - started < 3.0


def test_a_robot_whose_pose_never_comes_whole_fails_though_the_rest_answers() -> None:
    with Emulator(SCENARIO, ["robot_1"]) as emu, \
            hostile(emu.urls["robot_1"], {"/data/odometry": cut_short}) as url:
        client = RobotinoClient(url, pose_url=emu.urls["robot_1"])
        with pytest.raises(MalformedReply, match="cut short"):
            client.odometry()
        assert client.bumper() is False  # the rest answers
        client.close()
        proxy = RealRobotProxy("robot_1", url, START, fail_after=0.5,
                               pose_url=emu.urls["robot_1"])
        with proxy:
            assert wait_for(lambda: proxy.failed, 5.0)
        assert proxy.failure == "answers but gave no valid odometry pose for 0.5 s"
