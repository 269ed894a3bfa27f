"""Schemathesis against the live service with viewer and operator tokens configured: every
operation, valid and invalid inputs, fuzzed headers, and the stateful links it infers from the
spec (``POST /harvest/jobs`` → get or cancel that job), never a 500 nor an undocumented 5xx.

Slow (minutes): ``make test`` leaves it out, CI runs it with ``-m slow``. The bulk runs on a
service without a cell (fast); the cell's routes run again on a simulated rig of their own
(127.0.0.95:1395), with the motions (``/home``, jobs) bounded, as each takes seconds.
"""

from __future__ import annotations

import contextlib
import threading
import time

import httpx2 as httpx
import pytest
import schemathesis
import uvicorn
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from hypothesis.errors import Flaky
from schemathesis import GenerationMode
from schemathesis.generation.stateful.state_machine import StepOutput

from app.service.main import create_app
from tests.fixtures.service import OPERATOR, VIEWER, free_port, make_settings

pytestmark = pytest.mark.slow

RIG_HOST, RIG_PORT = "127.0.0.95", 1395
TOKENS = {"operator": OPERATOR, "viewer": VIEWER}
ROLES = ["operator", "viewer", "fuzzed"]  # fuzzed: the Authorization schemathesis generates
MODES = (GenerationMode.POSITIVE, GenerationMode.NEGATIVE)
EXAMPLES = 100  # per operation and mode, on the service without a cell


class Requests:
    """Every request made, and every one answered with a 500 or an undocumented 5xx."""

    def __init__(self):
        self.count = 0
        self.by_status: dict[int, int] = {}
        self.seen: dict[tuple[str, int], int] = {}  # (operation, status) → how many
        self.failures: list[str] = []

    def send(self, case, role: str):
        if role in TOKENS:  # else the header schemathesis generated (or none) stays
            headers = dict(case.headers or {})
            headers["Authorization"] = f"Bearer {TOKENS[role]}"
            case.headers = headers
        response = case.call(timeout=60)
        self.count += 1
        status = response.status_code
        self.by_status[status] = self.by_status.get(status, 0) + 1
        key = (case.operation.label, status)
        self.seen[key] = self.seen.get(key, 0) + 1
        documented = {str(s) for s in case.operation.definition.raw.get("responses", {})}
        if status == 500 or (status >= 500 and str(status) not in documented):
            self.failures.append(
                f"{case.operation.label} as {role} → {status}: {response.text[:300]}\n"
                f"  {case.as_curl_command()[:600]}"
            )
        return response


@contextlib.contextmanager
def serving(settings_):
    """The app under uvicorn on a free loopback port; yields its base URL once it answers."""
    port = free_port()
    app = create_app(settings_.model_copy(update={"port": port}))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120  # a rig's service starts its cell first
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "the service did not start"
        time.sleep(0.1)
    try:
        yield url, app
    finally:
        server.should_exit = True
        thread.join(30)


def fuzz(op, mode: GenerationMode, examples: int, requests: Requests) -> None:
    """``examples`` generated requests of one operation, each as one of the roles."""

    @given(case=op.as_strategy(generation_mode=mode), role=st.sampled_from(ROLES))
    @settings(
        max_examples=examples,
        deadline=None,
        database=None,
        derandomize=True,
        suppress_health_check=list(HealthCheck),
    )
    def run(case, role):
        requests.send(case, role)

    run()


def stateful(
    schema, requests: Requests, *, scenarios: int, steps: int, before=None, roles=ROLES
) -> None:
    """Schemathesis's state machine over ``schema``: chains of calls that follow the links it
    infers (a job's id from ``POST /harvest/jobs`` into ``GET``/``cancel``), as the roles in
    turn; ``before(case)`` may adjust a case before it is sent."""
    base = schema.as_state_machine()

    class Machine(base):
        def step(self, input):
            case = input.case
            if before is not None:
                before(case)
            response = requests.send(case, roles[requests.count % len(roles)])
            return StepOutput(response, case)

    # The server's state changes under the chains (a job started, a stop latched), so a chain
    # replayed need not draw the same steps and hypothesis stops with Flaky: as schemathesis's
    # own runner does, that ends one run and another starts. A 5xx is recorded by ``requests``,
    # not raised, so nothing is lost by that.
    machine_settings = settings(
        max_examples=scenarios,
        stateful_step_count=steps,
        deadline=None,
        database=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    before_runs = requests.count
    for _ in range(3):
        with contextlib.suppress(Flaky):
            Machine.run(settings=machine_settings)
    assert requests.count - before_runs >= scenarios, "the state machine hardly ran"


def report(requests: Requests, what: str) -> None:
    statuses = ", ".join(f"{s}: {n}" for s, n in sorted(requests.by_status.items()))
    print(f"\nschemathesis {what}: {requests.count} requests ({statuses})")
    assert not requests.failures, "\n\n".join(requests.failures[:20])


def test_no_operation_fails_with_5xx_for_any_role_input_or_header(tmp_path):
    """Without a cell: every operation, 100 valid and 100 invalid examples each, then the
    state machine."""
    s = make_settings(tmp_path, operator_tokens=[OPERATOR], viewer_tokens=[VIEWER])
    requests = Requests()
    with serving(s) as (url, _):
        schema = schemathesis.openapi.from_url(url + "/api/v1/openapi.json")
        operations = [r.ok() for r in schema.get_all_operations()]
        assert len(operations) >= 15
        for op in operations:
            for mode in MODES:
                fuzz(op, mode, EXAMPLES, requests)
        stateful(schema, requests, scenarios=40, steps=8)
    report(requests, "without a cell")
    assert requests.by_status.get(401, 0) > 0 and requests.by_status.get(403, 0) > 0
    assert requests.count >= len(operations) * len(MODES) * EXAMPLES


MOVING = ("/home", "/stop", "/harvest")  # their motions take seconds on the simulated rig


@pytest.fixture(scope="module")
def cell_service(tmp_path_factory):
    from robot.sim.process import sim_rig

    tmp = tmp_path_factory.mktemp("fuzz-cell")
    with sim_rig("default", host=RIG_HOST, port=RIG_PORT, log_file=tmp / "rig.log") as rig:
        s = make_settings(
            tmp,
            rig="sim",
            rig_host=RIG_HOST,
            rig_port=RIG_PORT,
            operator_tokens=[OPERATOR],
            viewer_tokens=[VIEWER],
        )
        with serving(s) as (url, app):
            viewer = {"Authorization": f"Bearer {VIEWER}"}
            deadline = time.monotonic() + 90
            while httpx.get(url + "/api/v1/fruits", headers=viewer).status_code != 200:
                assert time.monotonic() < deadline, "no perception cycle within 90 s"
                time.sleep(0.3)
            yield url, app, rig


def test_the_cells_routes_never_fail_with_5xx_on_the_simulated_rig(cell_service):
    """The routes that need a cell: 20 examples a mode for those that only read, 3 for the
    motions, and a few stateful chains of which at most two start a harvest job."""
    url, app, _rig = cell_service
    requests = Requests()
    schema = schemathesis.openapi.from_url(url + "/api/v1/openapi.json")
    cell = schema.include(path_regex="fruits|cameras|state|calibration|health|home|stop")
    for op in [r.ok() for r in cell.exclude(path_regex="stream").get_all_operations()]:
        moving = op.path.endswith(MOVING)
        for mode in MODES:
            fuzz(op, mode, 3 if moving else 20, requests)
    jobs = {"started": 0}

    def at_most_two_jobs(case):
        """Give two job requests a method the cell has, so that the links are followed; only
        those the operator sends (a viewer's gets its 403, and two of them left no 202)."""
        body = case.body
        is_job = case.method.upper() == "POST" and case.path.endswith("/harvest/jobs")
        as_operator = roles[requests.count % len(roles)] == "operator"  # as stateful() sends
        if is_job and as_operator and isinstance(body, dict) and jobs["started"] < 2:
            case.body = {"method": "analytical", "fruits": None}  # all it sees
            jobs["started"] += 1

    home = httpx.post(url + "/api/v1/home", headers=op_auth(), timeout=90)  # a stop is latched
    assert home.status_code == 200, home.text
    harvest = schema.include(path_regex="harvest")
    # mostly as the operator: a chain's cancel must be allowed to reach the job
    roles = ("operator", "operator", "viewer")
    stateful(harvest, requests, scenarios=10, steps=6, before=at_most_two_jobs, roles=roles)
    runtime = app.state.runtime
    deadline = time.monotonic() + 240
    while runtime.jobs is not None and runtime.jobs.current is not None:  # let it end
        assert time.monotonic() < deadline, "a fuzzed job did not end within 240 s"
        httpx.post(f"{url}/api/v1/harvest/jobs/{runtime.jobs.current}/cancel", headers=op_auth())
        time.sleep(1.0)
    report(requests, "on the simulated rig")
    assert requests.seen.get(("POST /api/v1/harvest/jobs", 202), 0) >= 1, requests.seen
    followed = [  # a job's own id reached these through the links (a made-up one is a 404)
        n
        for (label, status), n in requests.seen.items()
        if "{job_id}" in label and status in (200, 202, 409)
    ]
    assert followed, {k: n for k, n in requests.seen.items() if "harvest" in k[0]}


def op_auth() -> dict[str, str]:
    return {"Authorization": f"Bearer {OPERATOR}"}
