"""The simulated PLBM bot in MuJoCo: joint targets in, physics between ticks, contact counts, offscreen frames."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from robot_server.retarget import JOINT_NAMES, JointLimits, forward
from shared.errors import ConfigError

ASSETS = Path(__file__).resolve().parent / "assets"
ROBOT = "plbm_bot"
ARM_BODIES = {f"{part}_{side}" for part in ("upper_arm", "forearm", "hand") for side in "lr"}
CONTACT_KINDS: tuple[str, ...] = ("table", "audience", "self")


def scene_path(robot: str = ROBOT) -> Path:
    """The scene.xml of a robot folder under assets/."""
    path = ASSETS / robot / "scene.xml"
    if not path.exists():
        known = sorted(p.name for p in ASSETS.iterdir() if (p / "scene.xml").exists())
        raise ConfigError(f"robot {robot!r} does not exist. Available robots: {known}")
    return path


@dataclass
class ContactCounts:
    """Contact-ticks of the arms with the table, the audience and the robot's own body."""

    table: int = 0
    audience: int = 0
    self: int = 0
    pairs: set[tuple[str, str]] = field(default_factory=set)

    def as_dict(self) -> dict[str, int]:
        """Counts by kind."""
        return {"table": self.table, "audience": self.audience, "self": self.self}


class SimRobot:
    """The MuJoCo model and data of a scene; `step_tick` advances the physics by one control period."""

    def __init__(self, robot: str = ROBOT, tick_hz: float = 30.0, keyframe: str = "home") -> None:
        self.name = robot
        self.model = mujoco.MjModel.from_xml_path(str(scene_path(robot)))
        self.data = mujoco.MjData(self.model)
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, keyframe)
        if key < 0:
            raise ConfigError(f"Keyframe {keyframe!r} does not exist.")
        mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        mujoco.mj_forward(self.model, self.data)
        self.actuators = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
                          for i in range(self.model.nu)]
        if tuple(self.actuators) != JOINT_NAMES:
            raise ConfigError(f"actuators {self.actuators} are not in the retargeting order {JOINT_NAMES}")
        self.qpos_adr = self.model.jnt_qposadr[self.model.actuator_trnid[:, 0]].copy()
        self.substeps = max(1, round(1.0 / (tick_hz * self.model.opt.timestep)))
        self.contacts = ContactCounts()
        self._body_of_geom = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, int(b))
                              for b in self.model.geom_bodyid]
        self._arm_of_geom = np.array([("lr".index(n[-1]) if n in ARM_BODIES else -1) for n in self._body_of_geom])
        self._renderer: mujoco.Renderer | None = None

    @property
    def physics_hz(self) -> float:
        """Physics rate [Hz]."""
        return 1.0 / self.model.opt.timestep

    def limits(self) -> JointLimits:
        """Joint limits from the model, in actuator order."""
        j = self.model.actuator_trnid[:, 0]
        return JointLimits(self.model.jnt_range[j, 0].copy(), self.model.jnt_range[j, 1].copy())

    @property
    def qpos(self) -> np.ndarray:
        """Joint angles (12,) in actuator order."""
        return self.data.qpos[self.qpos_adr].copy()

    def step_tick(self, targets: np.ndarray) -> dict[str, int]:
        """Hold position targets (12,) for one control period; returns this tick's new contact-ticks by kind."""
        self.data.ctrl[:] = targets
        touching: set[tuple[str, str]] = set()
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, self.data)
            touching |= self._arm_contacts()
        kinds = dict.fromkeys(CONTACT_KINDS, 0)
        for _, other in touching:
            kinds[other if other in ("table", "audience") else "self"] += 1
        self.contacts.table += kinds["table"]
        self.contacts.audience += kinds["audience"]
        self.contacts.self += kinds["self"]
        self.contacts.pairs |= touching
        return kinds

    def _arm_contacts(self) -> set[tuple[str, str]]:
        """(arm body, other body) pairs in contact now; links of the same arm touching each other do not count."""
        n = self.data.ncon
        if n == 0:
            return set()
        geoms = self.data.contact.geom[:n]  # (n, 2)
        a, b = self._arm_of_geom[geoms[:, 0]], self._arm_of_geom[geoms[:, 1]]  # arm id per side: -1 none, 0 l, 1 r
        keep = ((a >= 0) | (b >= 0)) & (a != b)
        out = set()
        for g1, g2 in geoms[keep]:
            n1, n2 = self._body_of_geom[g1], self._body_of_geom[g2]
            arm, other = (n1, n2) if n1 in ARM_BODIES else (n2, n1)
            if other != "world":
                out.add((arm, other))
        return out

    def place(self, q: np.ndarray) -> None:
        """Put the joints at `q` (12,) [rad] without simulating (a recorded pose, to render it)."""
        self.data.qpos[self.qpos_adr] = q
        mujoco.mj_forward(self.model, self.data)

    def render(self, camera: str = "front", width: int = 320, height: int = 240) -> np.ndarray:
        """An RGB frame (H, W, 3) rendered offscreen (MUJOCO_GL=egl)."""
        if self._renderer is None or (self._renderer.width, self._renderer.height) != (width, height):
            self._renderer = mujoco.Renderer(self.model, height, width)
        self._renderer.update_scene(self.data, camera=camera)
        # without shadows and reflections: 8 times faster in a software renderer (7.7 -> 60 views a second here)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        return self._renderer.render()

    def close(self) -> None:
        """Free the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class Execution:
    """The robot run beside a command stream, tick by tick, as the live robot runs (the offline experiments): the
    joints measured before each command (where the last line checks from), the executed limb vectors and the arms'
    contacts after."""

    def __init__(self, q0: np.ndarray, robot: str = ROBOT, tick_hz: float = 30.0) -> None:
        self.robot = SimRobot(robot, tick_hz)
        self.robot.place(np.asarray(q0, dtype=np.float64))
        self.poses: list[np.ndarray] = []

    @property
    def measured(self) -> np.ndarray:
        """The joint angles (12,) now."""
        return self.robot.qpos

    def step(self, q: np.ndarray) -> None:
        """Run one tick towards the joint targets (12,)."""
        self.robot.step_tick(q)
        self.poses.append(forward(self.robot.qpos))

    @property
    def executed(self) -> np.ndarray:
        """The executed limb vectors (T, 18), one per step."""
        return np.asarray(self.poses)
