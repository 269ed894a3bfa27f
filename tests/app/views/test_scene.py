"""The viser scene without a cell: built from a made-up snapshot, checked as a client sees it
(over viser's own websocket) — node names from app.views.names, the plan, removal of a fruit
that is gone, and the redraw rate."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from app.views import names as N
from app.views.scene import Scene3D
from app.views.snapshot import SceneSources, TruthFeed
from localisation.geometry import quat_to_matrix
from robot.kinematics import FR3Kinematics
from tests.fixtures import scene_fakes
from tests.fixtures.viser_client import count_updates, scene_nodes

METHODS = ["analytical", "sphere_fit", "shape_fit"]


@pytest.fixture
def scene():
    state = {"snap": scene_fakes.snapshot(1, METHODS), "q": scene_fakes.Q, "width": 0.03}
    sources = SceneSources(
        robot=lambda: {
            "q": state["q"],
            "gripper_width": state["width"],
            "time_s": time.monotonic(),
        },
        snapshot=lambda: state["snap"],
        methods=lambda: METHODS,
        truth=TruthFeed(scene_fakes.truth),
    )
    s = Scene3D(FR3Kinematics(), sources, port=0, hz=15.0)
    s.start()
    s.state = state
    yield s
    s.stop()


def expect(*paths: str) -> set[str]:
    return {N.viser_name(p) for p in paths}


def test_a_client_gets_every_node_of_the_scheme(scene):
    time.sleep(0.5)
    nodes = scene_nodes(scene.port)
    want = expect(
        N.WORLD,
        N.ROBOT,
        *(N.robot_link(f"link{i}") for i in range(8)),
        N.robot_link("hand"),
        N.camera("fix"),
        N.camera_image("fix"),
        N.camera("eih"),
        N.camera_image("eih"),
        N.TCP,
        N.PREGRASP,
        N.GRASP,
    )
    for f in (0, 1):
        want |= expect(
            N.fruit_surface(f, "fix"),
            N.fruit_surface(f, "eih"),
            N.fruit_cloud(f, "fix"),
            N.fruit_cloud(f, "eih"),
            N.fruit_truth(f),
            N.fruit_label(f),
            *(N.fruit_g(f, m) for m in METHODS),
            N.fruit_g_region(f, "shape_fit"),
        )
    missing = want - nodes.keys()
    assert not missing, sorted(missing)
    assert nodes[N.viser_name(N.camera_image("fix"))] == "CameraFrustumMessage"
    assert nodes[N.viser_name(N.fruit_cloud(0, "fix"))] == "PointCloudMessage"
    # a method that did not locate the fruit has no G node
    assert N.viser_name(N.fruit_g(0, "eye_in_hand")) not in nodes
    assert N.viser_name(N.fruit_g_region(0, "sphere_fit")) not in nodes  # no covariance


def test_a_g_with_a_covariance_is_drawn_with_its_95_percent_region(scene):
    time.sleep(0.5)
    node = scene._fruit_nodes[0][N.fruit_g_region(0, "shape_fit")]
    # the semi-axes √χ²₃(95 %) × (2, 1, 0.5) mm, longest first, along x, y, z
    assert np.allclose(node.scale, np.sqrt(7.8147) * np.array([2e-3, 1e-3, 0.5e-3]), rtol=1e-4)
    R = quat_to_matrix(np.asarray(node.wxyz))
    assert np.allclose(np.abs(R), np.eye(3), atol=1e-6)
    assert np.allclose(node.position, scene._fruit_nodes[0][N.fruit_g(0, "shape_fit")].position)


def test_the_robot_follows_the_joints(scene):
    from robot.kinematics import FR3Kinematics

    time.sleep(0.3)
    hand = scene._links["hand"]
    T = FR3Kinematics().fk(scene_fakes.Q, "hand")
    assert np.allclose(hand.position, T[:3, 3], atol=1e-6)


def test_the_fingers_open_to_the_hands_width(scene):
    def gap() -> float:
        left, right = scene._links["leftfinger"], scene._links["rightfinger"]
        return float(np.linalg.norm(np.subtract(left.position, right.position)))

    time.sleep(0.3)
    assert abs(gap() - 0.03) < 1e-6  # finger frames sit on the joint axis, width apart
    scene.state["width"] = 0.07
    time.sleep(0.3)
    assert abs(gap() - 0.07) < 1e-6


def test_a_fruit_no_longer_seen_is_removed_and_a_plan_is_shown(scene):
    time.sleep(0.3)
    scene.state["snap"] = scene_fakes.snapshot(2, fruits=1)
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.0, 0.5]
    scene.on_event("harvest.plan", {"G": [0.5, 0, 0.5], "T_pregrasp": T, "T_grasp": T})
    time.sleep(0.5)
    nodes = scene_nodes(scene.port)
    assert N.viser_name(N.fruit_g(0, "sphere_fit")) in nodes
    assert not [n for n in nodes if n.startswith(N.viser_name(N.fruit(1)))]
    assert np.allclose(scene._grasp.position, [0.5, 0.0, 0.5])
    assert scene._grasp.visible and scene._pregrasp.visible


def test_the_scene_redraws_at_10_hz_or_more(scene):
    moving = threading.Event()

    def move():  # the arm moves: every redraw has a new TCP pose to send
        while not moving.is_set():
            scene.state["q"] = scene_fakes.Q + 0.2 * np.sin(time.monotonic())
            time.sleep(0.01)

    mover = threading.Thread(target=move)
    mover.start()
    time.sleep(0.3)
    seconds = 2.0
    try:
        n = count_updates(scene.port, N.viser_name(N.TCP), seconds=seconds)
    finally:
        moving.set()
        mover.join()
    assert scene.rate.hz >= 10, scene.rate.hz
    # the TCP's pose is sent on every redraw (orientation and position: two messages)
    assert n / 2 / seconds >= 10 * 0.8, n


def test_an_arm_at_rest_is_redrawn_once_a_second_and_a_move_at_once(scene):
    time.sleep(0.3)
    seconds = 2.0
    n = count_updates(scene.port, N.viser_name(N.TCP), seconds=seconds)
    assert scene.rate.hz >= 10, scene.rate.hz  # the scene still redraws at its rate
    assert n / 2 <= seconds + 1, n  # but the TCP at rest is sent about once a second
    scene.state["q"] = scene_fakes.Q + 1e-3  # a move of 1 mrad is drawn at the next redraw
    time.sleep(0.3)
    T = FR3Kinematics().fk(scene.state["q"], "hand")
    assert np.allclose(scene._links["hand"].position, T[:3, 3], atol=1e-6)
