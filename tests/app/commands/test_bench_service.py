"""``pickpoint bench service``'s parts: the keep-alive client, the old revision's service run from
a git worktree, the figures and the plot (the full benchmark needs the rig and minutes)."""

from __future__ import annotations

import argparse
import json
import subprocess
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from app.commands.bench import service
from app.commands.bench.served import ROOT, Client, serve_child, worktree


class Closing(BaseHTTPRequestHandler):
    """Answers 200 with the request count, and closes every other connection after its reply
    (as a server's keep-alive timeout does)."""

    protocol_version = "HTTP/1.1"
    count = 0

    def do_GET(self):
        Closing.count += 1
        body = str(Closing.count).encode()
        self.send_response(200)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)
        self.close_connection = Closing.count % 2 == 1

    def log_message(self, *args):
        pass


def test_the_client_keeps_its_connection_and_opens_it_again_when_the_server_closed_it():
    server = ThreadingHTTPServer(("127.0.0.1", 0), Closing)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        with Client(f"http://127.0.0.1:{server.server_port}") as client:
            replies = [client.get("/") for _ in range(4)]
    finally:
        server.shutdown()
        server.server_close()
    assert replies == [(200, b"1"), (200, b"2"), (200, b"3"), (200, b"4")]


@pytest.mark.slow  # half a minute or more: CI runs it in `make test-slow`
def test_the_baseline_service_runs_from_its_worktree_and_the_worktree_goes_after():
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    with worktree("HEAD") as (tree, commit):
        assert commit == head and (tree / "app" / "commands" / "bench" / "served.py").is_file()
        init = tree / "app" / "__init__.py"
        init.write_text(init.read_text() + '\n__version__ = "from-the-worktree"\n')
        with serve_child(rig="none", source=tree) as base, Client(base) as client:
            status, reply = client.get("/api/v1/health")
    assert status == 200 and json.loads(reply)["version"] == "from-the-worktree"
    assert not tree.exists()
    listed = subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "list"], capture_output=True, text=True
    ).stdout
    assert str(tree) not in listed


def test_a_baseline_that_is_no_revision_is_a_clear_error():
    with pytest.raises(RuntimeError, match="--baseline no-such-rev"), worktree("no-such-rev"):
        pass


def test_figures_and_the_plot(tmp_path):
    samples = {m: [0.001, 0.002, 0.003] for m in service.MEASURES}
    samples[f"adaboost ×{service.BATCH}"] = [0.05, 0.05, 0.2]
    figures = service._figures(samples)
    batch = figures[f"adaboost ×{service.BATCH}"]
    assert batch["requests"] == 3 and batch["median_ms"] == 50.0
    assert batch["observations_per_s"] == round(3 * service.BATCH / 0.3, 1)
    assert figures["GET /health"] == {"requests": 3, "median_ms": 2.0, "p90_ms": 2.8}
    api = {"baseline": {"rev": "abc"}, "none": {"old": figures, "new": figures}}
    api["sim"] = {"new": figures}  # a phase without the baseline
    path = tmp_path / "service.png"
    service.plot({"machine": "test machine", "api": api}, str(path))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_without_the_rig_both_services_are_measured_and_drawn(tmp_path):
    args = argparse.Namespace(
        host=None,
        port=None,
        seconds=2.0,
        n=10,
        seed=0,
        scenario=None,
        baseline="HEAD",
        no_rig=True,
        plot=str(tmp_path / "service.png"),
    )
    result = service.bench_service(args)
    api = result["api"]
    assert "sim" not in api and result["perception_cycle"] is None
    for side in ("old", "new"):
        one = api["none"][side]["analytical_ray ×1"]
        assert one["requests"] >= 3 and 0 < one["median_ms"] < 1000
        assert api["none"][side][f"adaboost ×{service.BATCH}"]["observations_per_s"] > 0
    assert (tmp_path / "service.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
