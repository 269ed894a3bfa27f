"""Every robot–world contact of every physics step, kept until read: what a trial counts.

The rig's ``contacts`` command answers the contacts of one physics step; a brush of a branch
lasting 20 ms falls between two polls. :class:`ContactLog` is fed by the physics loop after
every step and accumulates, per pair (what touched, what was touched), the first and last
simulated time, the steps in contact and the largest normal force; ``read(reset=True)`` hands
the log over and starts a new one.

What touched is classified from MuJoCo's body names: an FR3 link (``robot0_fr3_link*``), the
Franka Hand (``robot0_hand`` and its fingers) or the held fruit (a fruit between both fingers,
touching anything but the robot). What was touched, from the geom's name: ``branch``,
``trunk``, ``fruit`` (any fruit; a trial tells its target from the others), ``leaf``, ``bin``,
``ground`` or ``other``.

Leaves collide with nothing (a leaf gives way); so that the log still sees a link or the hand
pass through one, :func:`sense_leaves` turns robot–leaf pairs into MuJoCo's *inactive*
contacts (``exclude`` 1): listed while they overlap, never pushed on by the solver (held
fruit–leaf pairs are not sensed: the fruit is meant to brush leaves).

Cost: one numpy pass over the step's contacts (none in free space), a dict update per pair
in contact; measured beside the step time in the report of issue 19.
"""

from __future__ import annotations

import re
from typing import Any

import mujoco
import numpy as np

ROBOT_PREFIX = "robot0_"
HAND_BODIES = ("hand", "left_finger", "right_finger")
TOUCHERS = ("link", "hand", "held_fruit")
TOUCHED = ("branch", "trunk", "fruit", "leaf", "bin", "ground", "other")
LEAF_SENSE_BIT = 2  # a contype bit only the robot's geoms and the leaves share
# A leaf's margin −LEAF_GAP and gap LEAF_GAP: a robot–leaf pair is listed once it penetrates
# (distance < margin + gap = 0) and would be pushed on only 1 m deep (distance < margin).
LEAF_GAP = 1.0
_TOUCHED_PATTERNS = (
    ("branch", re.compile(r"branch\d+$")),
    ("trunk", re.compile(r"trunk$")),
    ("fruit", re.compile(r"fruit\d+$")),
    ("leaf", re.compile(r"leaf\d+$")),
    ("bin", re.compile(r"bin_")),
    ("ground", re.compile(r"ground$")),
)


def toucher_class(body: str) -> str | None:
    """``link`` or ``hand`` for the robot's bodies, None for anything else."""
    if not body.startswith(ROBOT_PREFIX):
        return None
    return "hand" if body.removeprefix(ROBOT_PREFIX) in HAND_BODIES else "link"


def touched_class(geom: str) -> str:
    """What a world geom is, from its name (see the module's docstring)."""
    return next((kind for kind, p in _TOUCHED_PATTERNS if p.match(geom)), "other")


def sense_leaves(model: mujoco.MjModel) -> int:
    """Make robot–leaf pairs inactive contacts (listed, never pushed on); returns how many
    robot geoms now sense leaves. The scene gives the leaves (robot/sim/scene.py) affinity
    LEAF_SENSE_BIT and gap LEAF_GAP; this sets that contype bit on the robot's colliding geoms
    and bodies, so every other pair collides as before."""
    robot = _robot_geoms(model) & ((model.geom_contype | model.geom_conaffinity) > 0)
    model.geom_contype[robot] |= LEAF_SENSE_BIT
    model.body_contype[np.unique(model.geom_bodyid[robot])] |= LEAF_SENSE_BIT
    return int(robot.sum())


class ContactLog:
    """Robot–world contacts accumulated over physics steps (call :meth:`step` after each)."""

    def __init__(self, model: mujoco.MjModel, fruit_geoms: np.ndarray):
        self.model = model
        self._names = [_geom_name(model, i) for i in range(model.ngeom)]
        bodies = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(b)) or "world"
            for b in model.geom_bodyid
        ]
        self._body_names = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "world"
            for b in range(model.nbody)
        ]
        kind = {"link": 0, "hand": 1}
        # per geom: 0 link, 1 hand, −1 not the robot; its fruit index or −1; 1 left finger,
        # 2 right finger, 0 neither; its body
        self._toucher_l = [kind.get(toucher_class(b) or "", -1) for b in bodies]
        fruit = np.full(model.ngeom, -1)
        fruit[np.asarray(fruit_geoms)] = np.arange(len(fruit_geoms))
        self._fruit_l = fruit.tolist()
        sides = {ROBOT_PREFIX + "left_finger": 1, ROBOT_PREFIX + "right_finger": 2}
        self._finger_l = [sides.get(b, 0) for b in bodies]
        self._body_l = model.geom_bodyid.tolist()
        self._elliptic = model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
        self._force = np.zeros(6)
        self._pairs: dict[tuple[int, int, int], list[float]] = {}
        self._since = 0.0
        self._steps = 0

    def step(self, data: mujoco.MjData) -> None:
        """Add this step's robot–world and held fruit–world contacts. Plain Python over
        lists: a step has a handful of contacts, where each numpy call costs more than the
        whole loop."""
        self._steps += 1
        n = data.ncon
        if n == 0:
            return
        con = data.contact
        a, b = con.geom1.tolist(), con.geom2.tolist()
        tou, fruit, finger = self._toucher_l, self._fruit_l, self._finger_l
        rows: list[tuple[int, int, int, int]] = []  # (contact, kind, robot body | fruit, world)
        left: set[int] = set()
        right: set[int] = set()
        for i in range(n):
            ga, gb = a[i], b[i]
            ka, kb = tou[ga], tou[gb]
            if (ka >= 0) == (kb >= 0):
                continue  # robot–robot, or world–world (held fruit: below)
            if ka < 0:
                ga, gb, ka = gb, ga, kb
            rows.append((i, ka, self._body_l[ga], gb))
            side = finger[ga]
            if side and fruit[gb] >= 0:
                (left if side == 1 else right).add(gb)
        held = left & right
        if held:
            for i in range(n):
                ga, gb = a[i], b[i]
                if gb in held:
                    ga, gb = gb, ga
                if ga in held and tou[gb] < 0:
                    rows.append((i, 2, ga, gb))
        if not rows:
            return
        adr = con.efc_address
        efc_force = data.efc_force
        t = float(data.time)
        seen: dict[tuple[int, int, int], float] = {}
        for i, kind, toucher, touched in rows:
            k = int(adr[i])
            if k < 0:
                f = 0.0  # an inactive contact (a leaf): no force
            elif self._elliptic:  # an elliptic contact's first row is its normal force
                f = abs(float(efc_force[k]))
            else:
                mujoco.mj_contactForce(self.model, data, i, self._force)
                f = abs(float(self._force[0]))
            key = (kind, toucher, touched)
            seen[key] = max(seen.get(key, 0.0), f)
        for key, f in seen.items():
            entry = self._pairs.get(key)
            if entry is None:
                self._pairs[key] = [t, t, 1, f]
            else:
                entry[1] = t
                entry[2] += 1
                if f > entry[3]:
                    entry[3] = f

    def read(self, now: float, reset: bool = True) -> dict[str, Any]:
        """The log since the last reset: ``since``/``until`` (sim time, s), ``steps`` and per
        pair ``toucher`` (class), ``toucher_body``, ``touched`` (class), ``touched_geom``,
        ``first_s``/``last_s``, ``steps`` and ``max_normal_force_n``."""
        contacts = []
        for (kind, r, gw), (first, last, steps, force) in sorted(
            self._pairs.items(), key=lambda kv: kv[1][0]
        ):  # r: the robot's body, or the held fruit's geom
            toucher_body = self._body_names[r] if kind < 2 else self._names[r]
            contacts.append(
                {
                    "toucher": TOUCHERS[kind],
                    "toucher_body": toucher_body,
                    "touched": touched_class(self._names[gw]),
                    "touched_geom": self._names[gw],
                    "first_s": first,
                    "last_s": last,
                    "steps": int(steps),
                    "max_normal_force_n": float(force),
                }
            )
        out = {"since": self._since, "until": now, "steps": self._steps, "contacts": contacts}
        if reset:
            self._pairs.clear()
            self._since, self._steps = now, 0
        return out


def _robot_geoms(model: mujoco.MjModel) -> np.ndarray:
    names = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(model.nbody)
    ]
    robot_body = np.array([n.startswith(ROBOT_PREFIX) for n in names])
    return robot_body[model.geom_bodyid]


def _geom_name(model: mujoco.MjModel, i: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or f"geom{i}"
