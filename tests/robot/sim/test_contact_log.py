"""The contact log on the compiled scene (MuJoCo, no rig process): what touched and what was
touched, classified from the names, for poses set straight into the physics state."""

import mujoco
import numpy as np
import pytest

from localisation import geometry as g
from robot.kinematics import FR3Kinematics
from robot.sim.contact_log import ContactLog, sense_leaves, touched_class, toucher_class
from robot.sim.scenario import load_scenario
from robot.sim.scene import SceneIndex, build_model
from robot.sim.world import generate_world

R_APPROACH = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


@pytest.mark.parametrize(
    ("body", "cls"),
    [
        ("robot0_fr3_link4", "link"),
        ("robot0_fr3_link0", "link"),
        ("robot0_hand", "hand"),
        ("robot0_left_finger", "hand"),
        ("robot0_right_finger", "hand"),
        ("fruit3", None),
        ("world", None),
    ],
)
def test_what_touched_is_named_from_the_body(body, cls):
    assert toucher_class(body) == cls


@pytest.mark.parametrize(
    ("geom", "cls"),
    [
        ("branch12", "branch"),
        ("trunk", "trunk"),
        ("fruit0", "fruit"),
        ("leaf117", "leaf"),
        ("bin_wall_xm", "bin"),
        ("ground", "ground"),
        ("stem3", "other"),
        ("geom77", "other"),
    ],
)
def test_what_was_touched_is_named_from_the_geom(geom, cls):
    assert touched_class(geom) == cls


@pytest.fixture(scope="module")
def scene():
    world = generate_world(load_scenario("default"))
    model = build_model(world)
    sense_leaves(model)
    return world, model, SceneIndex.resolve(model, world), mujoco.MjData(model)


def _pose(scene, p, width, q0=None):
    _world, model, index, data = scene
    ik = FR3Kinematics().ik(g.make_transform(R_APPROACH, p), q0)
    assert ik.success
    arm = [model.joint(f"robot0_fr3_joint{i}").qposadr[0] for i in range(1, 8)]
    fingers = [model.joint(f"robot0_finger_joint{i}").qposadr[0] for i in (1, 2)]
    data.qpos[arm] = ik.q
    data.qpos[fingers] = width / 2
    mujoco.mj_forward(model, data)
    log = ContactLog(model, index.fruit_geom)
    log.step(data)
    return log.read(float(data.time))


def test_the_arm_at_rest_in_free_space_logs_nothing(scene):
    log = _pose(scene, np.array([0.30, -0.10, 0.55]), 0.08)
    assert log["steps"] == 1 and log["contacts"] == []


def test_a_hand_in_a_leaf_is_listed_and_not_pushed_on(scene):
    world, model, _, data = scene
    leaf = next(i for i, leaf in enumerate(world.leaves) if leaf.occludes is not None)
    log = _pose(scene, world.leaves[leaf].centre, 0.0)
    on_leaf = [c for c in log["contacts"] if c["touched_geom"] == f"leaf{leaf}"]
    assert on_leaf and {c["toucher"] for c in on_leaf} <= {"hand", "link"}
    assert all(c["max_normal_force_n"] == 0.0 for c in on_leaf)
    leaf_geom = model.geom(f"leaf{leaf}").id
    rows = [
        i for i in range(data.ncon) if leaf_geom in (data.contact.geom1[i], data.contact.geom2[i])
    ]
    assert rows and all(data.contact.exclude[i] == 1 for i in rows), "inactive: no force"


def _held_on_the_ground(scene):
    world, _model, index, data = scene
    fruit = world.fruits[0]
    p = np.array([0.45, 0.0, fruit.radius - 0.005])  # the fruit 5 mm into the ground
    a = index.fruit_joint_qpos[0]
    data.qpos[a : a + 3] = p
    data.qpos[a + 3 : a + 7] = [1, 0, 0, 0]
    return _pose(scene, p, 2 * fruit.radius - 0.003)


def test_a_held_fruit_on_the_ground_counts_as_held_fruit(scene):
    log = _held_on_the_ground(scene)
    classes = {(c["toucher"], c["toucher_body"], c["touched"]) for c in log["contacts"]}
    assert ("held_fruit", "fruit0", "ground") in classes
    assert ("hand", "robot0_left_finger", "fruit") in classes
    assert ("hand", "robot0_right_finger", "fruit") in classes
    grip = [c for c in log["contacts"] if c["touched_geom"] == "fruit0"]
    assert max(c["max_normal_force_n"] for c in grip) > 0


def test_the_log_accumulates_steps_and_resets_when_read(scene):
    _world, model, index, data = scene
    _held_on_the_ground(scene)
    log = ContactLog(model, index.fruit_geom)
    for k in range(5):
        data.time = 0.001 * k
        log.step(data)
    first = log.read(now=0.005)
    assert first["steps"] == 5 and first["since"] == 0.0 and first["until"] == 0.005
    pair = first["contacts"][0]
    assert pair["steps"] == 5 and pair["first_s"] == 0.0 and pair["last_s"] == pytest.approx(0.004)
    assert log.read(now=0.006) == {"since": 0.005, "until": 0.006, "steps": 0, "contacts": []}
