"""``cueball serve`` as a process (issue 30, item 11): work whose client left is dropped, and a
SIGTERM stops the server within seconds even with plans queued and running."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

pytest.importorskip("fastapi")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _plan_body() -> bytes:
    """A reach shot on a fixed world, planned with the shipped 1-ball OC model (seconds)."""
    world = {"table": {"vertices": [[0, 0], [500, 0], [500, 400], [0, 400]]},
             "positions": [[100.0, 200.0]]}
    return json.dumps({"world": world, "task": "reach", "target": [400.0, 120.0],
                       "model": "oc-rect-1b"}).encode()


def _send(port: int, body: bytes) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port))
    s.sendall(b"POST /api/plan HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
              + f"Content-Length: {len(body)}\r\n\r\n".encode() + body)
    return s


@pytest.fixture
def server():
    port = _free_port()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "cueball", "serve", "--port", str(port),
                             "--models", "shipped:oc-rect-1b", "--workers", "1"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 60
    while time.time() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.2)
    else:
        proc.kill()
        pytest.fail("the server did not start")
    yield port, proc
    if proc.poll() is None:
        proc.kill()
    proc.wait(10)


def _log(proc) -> str:
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    return out


def test_abandoned_plans_are_dropped(server):
    port, proc = server
    body = _plan_body()
    t0 = time.time()
    alone = _send(port, body)
    reply = alone.recv(1 << 20)
    while b"\r\n\r\n" not in reply or not reply.rstrip().endswith(b"}"):
        reply += alone.recv(1 << 20)
    one = time.time() - t0  # one shot, alone
    alone.close()
    assert b" 200 " in reply.split(b"\r\n")[0]
    left = [_send(port, body) for _ in range(6)]  # six clients that leave at once
    time.sleep(0.3)
    for s in left:
        s.close()
    t0 = time.time()
    live = _send(port, body)  # answered after at most the one running shot, not six more
    reply = live.recv(1 << 20)
    waited = time.time() - t0
    live.close()
    assert b" 200 " in reply.split(b"\r\n")[0]
    assert waited < 3 * one + 2, (waited, one)
    assert "cancelled" in _log(proc)


def test_sigterm_stops_queued_and_running_plans_within_seconds(server):
    port, proc = server
    clients = [_send(port, _plan_body()) for _ in range(6)]  # a queue of six shots
    time.sleep(1.0)
    t0 = time.time()
    proc.send_signal(signal.SIGTERM)
    proc.wait(30)
    assert time.time() - t0 < 5
    for s in clients:
        s.close()
