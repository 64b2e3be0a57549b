"""Recording a robot session: rerun logging (the one module that touches rerun; a `.rrd` file by default, never a
viewer in tests) and the video rendered from the executed joint angles after the session."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from robot_server.retarget import TORSO_TO_WORLD
from robot_server.sim import SimRobot
from shared.boundary import Box
from shared.features import DEFAULT_GEOMETRY, arm_points
from shared.rerun_web import RerunWebServer

SOURCE_IDS = {"fresh": 0, "last": 1, "recalled": 2, "rest": 3}
SHOULDER_CENTRE_M = (0.0, 0.0, 1.25)  # where plbm_bot.xml puts the shoulder centre (the torso frame's origin)
OPERATOR_BESIDE_M = 0.9  # the received skeleton stands this far to the robot's right in the 3D view


@dataclass(frozen=True)
class ViewConfig:
    """The live view: rerun's web viewer and its data, served by a `rerun --serve-web` child bound to `view_host`,
    fed with this process's live stream."""

    view: Literal["off", "web"] = "off"  # web: serve the viewer and print its URL (the .rrd is written beside it)
    view_host: str = "127.0.0.1"  # where the page and its data are served (loopback; 0.0.0.0 for other machines)
    view_port: int = 9090  # the page's port; the data stream takes the next one
    view_camera_every_s: float = 2.0  # the robot's own camera image, this often (rendered on a thread of its own)


def blueprint() -> Any:
    """The page's layout: what to look at first (the robot in 3D beside the operator's received skeleton) is largest;
    the sources, latency and safety counters below; the robot's own camera at the side."""
    import rerun.blueprint as rrb

    recent = rrb.VisibleTimeRange("tick", start=rrb.TimeRangeBoundary.cursor_relative(seq=-300),
                                  end=rrb.TimeRangeBoundary.cursor_relative())  # the last 10 s scroll by

    def plot(origin: str, name: str) -> Any:
        return rrb.TimeSeriesView(origin=origin, name=name, time_ranges=recent)

    return rrb.Blueprint(rrb.Vertical(
        rrb.Horizontal(rrb.Spatial3DView(origin="world",
                                         name="Robot as executed, with the operator as received beside it",
                                         eye_controls=rrb.EyeControls3D(position=(1.9, -2.6, 1.9),
                                                                        look_target=(0.2, -0.45, 1.0),
                                                                        eye_up=(0.0, 0.0, 1.0))),
                       rrb.Vertical(rrb.Spatial2DView(origin="camera", name="Robot camera"),
                                    plot("head", "Head: operator and neck [rad]")),
                       column_shares=[3, 1]),
        rrb.Horizontal(plot("signals/source", "Source: 0 fresh, 1 last, 2 recalled, 3 rest"),
                       plot("timing", "Latency by stage and tick [ms]"), plot("safety", "Safety counters")),
        row_shares=[3, 2]), collapse_panels=True)


class RobotLinks:
    """The robot's and the scene's geoms as the simulated robot executes them: capsules as thick lines, boxes as
    boxes."""

    def __init__(self, robot: SimRobot) -> None:
        import mujoco

        m = robot.model
        self.robot = robot
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) or f"geom{i}" for i in range(m.ngeom)]
        visible = [i for i in range(m.ngeom) if names[i] != "floor" and m.geom_rgba[i, 3] > 0]
        kind = [int(t) for t in m.geom_type]
        g = mujoco.mjtGeom
        self.capsules = [i for i in visible if kind[i] == int(g.mjGEOM_CAPSULE)]
        self.boxes = [i for i in visible if kind[i] in (int(g.mjGEOM_BOX), int(g.mjGEOM_CYLINDER))]
        self.spheres = [i for i in visible if kind[i] == int(g.mjGEOM_SPHERE)]
        rgba = np.where((m.geom_matid >= 0)[:, None], m.mat_rgba[np.maximum(m.geom_matid, 0)], m.geom_rgba)
        self.rgba = (rgba * 255).astype(np.uint8)

    def log(self, rr: Any, rec: Any) -> None:
        """The links where they are now."""
        import mujoco

        m, d = self.robot.model, self.robot.data
        c = self.capsules
        axis = d.geom_xmat[c].reshape(-1, 3, 3)[:, :, 2] * m.geom_size[c, 1:2]  # (N, 3) half-length along z
        strips = np.stack([d.geom_xpos[c] - axis, d.geom_xpos[c] + axis], axis=1)
        rec.log("world/robot/links", rr.LineStrips3D(strips, radii=m.geom_size[c, 0], colors=self.rgba[c]))
        b = self.boxes
        half = m.geom_size[b].copy()
        cyl = m.geom_type[b] == int(mujoco.mjtGeom.mjGEOM_CYLINDER)  # a cylinder drawn as its bounding box
        half[cyl] = np.stack([half[cyl, 0], half[cyl, 0], half[cyl, 1]], axis=1)
        quats = []
        for i in b:
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, d.geom_xmat[i])
            quats.append([q[1], q[2], q[3], q[0]])  # rerun: x, y, z, w
        rec.log("world/robot/shells", rr.Boxes3D(centers=d.geom_xpos[b], half_sizes=half,
                                                 quaternions=quats, colors=self.rgba[b], fill_mode="solid"))
        s = self.spheres
        rec.log("world/robot/spheres", rr.Points3D(d.geom_xpos[s], radii=m.geom_size[s, 0], colors=self.rgba[s]))


class CameraThread:
    """The robot's own camera, rendered at a low rate on a thread (software rendering takes tens of ms: never on the
    control loop), from a copy of the joint angles."""

    def __init__(self, rr: Any, rec: Any, robot_name: str, every_s: float) -> None:
        self.rr, self.rec, self.every_s = rr, rec, every_s
        self.robot_name = robot_name
        self._qpos: np.ndarray | None = None
        self._tick = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="robot-camera", daemon=True)
        self._thread.start()

    def offer(self, tick: int, qpos: np.ndarray) -> None:
        """The newest joint angles."""
        with self._lock:
            self._qpos, self._tick = qpos.copy(), tick

    def _run(self) -> None:
        sim = SimRobot(self.robot_name)
        try:
            while not self._stop.wait(self.every_s):
                with self._lock:
                    qpos, tick = self._qpos, self._tick
                if qpos is None:
                    continue
                sim.place(qpos)
                image = sim.render("front")
                self.rec.set_time("tick", sequence=tick)
                self.rec.log("camera", self.rr.Image(image).compress(jpeg_quality=70))
        finally:
            sim.close()

    def close(self) -> None:
        """Stop rendering."""
        self._stop.set()
        self._thread.join(10.0)


class Recorder:
    """Does nothing: `--rerun off`."""

    path: Path | None = None
    url: str | None = None  # the live page, when one is served

    def tick(self, tick: int, **values: Any) -> None:
        """Log one tick."""

    def event(self, tick: int, text: str, level: str = "INFO") -> None:
        """Log an event (a loss, a takeover, a reject)."""

    def close(self) -> None:
        """Flush and close."""


class RerunRecorder(Recorder):
    """Logs to a `.rrd` file (`file`), a spawned viewer (`spawn`) or a running one (`connect ADDR`)."""

    def __init__(self, mode: str, path: Path | None, boundary: Box, view: ViewConfig = ViewConfig(),
                 robot: SimRobot | None = None) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream("plbm-robot")
        self.url: str | None = None
        kind, _, arg = mode.partition(" ")
        sinks: list[Any] = []
        if kind == "file":
            assert path is not None
            path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(path)))
            self.path = path
        elif kind == "spawn":
            self.rec.spawn(default_blueprint=blueprint())
        elif kind == "connect":
            sinks.append(rr.GrpcSink(arg or "rerun+http://127.0.0.1:9876/proxy"))
        self.server: RerunWebServer | None = None
        if view.view == "web":  # the page and its data, served by a rerun child bound to view_host
            log_dir = path.parent if path is not None else Path("runs")
            self.server = RerunWebServer(view.view_host, view.view_port, log_dir / "viewer.log")
            sinks.append(rr.GrpcSink(self.server.grpc_uri))
            self.url = self.server.url
        if sinks:
            self.rec.set_sinks(*sinks, default_blueprint=blueprint())
        self.links = RobotLinks(robot) if robot is not None else None
        self.camera = (CameraThread(rr, self.rec, robot.name, view.view_camera_every_s)
                       if robot is not None and view.view == "web" else None)
        lo, hi = np.asarray(boundary.lower_m), np.asarray(boundary.upper_m)
        # the poses and the boundary live in the torso frame; placed on the robot's shoulders in the robot's world
        self.rec.log("world/torso", rr.Transform3D(translation=SHOULDER_CENTRE_M, mat3x3=TORSO_TO_WORLD), static=True)
        self.rec.log("world/torso/boundary", rr.Boxes3D(centers=[(lo + hi) / 2], half_sizes=[(hi - lo) / 2],
                                                        colors=[(255, 160, 0)]), static=True)
        # the operator's received skeleton stands beside the robot, where it is easy to compare
        beside = np.add(SHOULDER_CENTRE_M, (0.0, -OPERATOR_BESIDE_M, 0.0))
        self.rec.log("world/operator", rr.Transform3D(translation=beside, mat3x3=TORSO_TO_WORLD), static=True)

    def _arms(self, entity: str, pose: np.ndarray, color: tuple[int, int, int]) -> None:
        pts = arm_points(pose, DEFAULT_GEOMETRY)  # (arm, 4, 3)
        self.rec.log(entity, self.rr.LineStrips3D(list(pts), colors=[color, color], radii=0.01))

    def tick(self, tick: int, **values: Any) -> None:
        """Operator pose when sent, decoded pose, style, source, search statistics."""
        rr = self.rr
        self.rec.set_time("tick", sequence=tick)
        self._arms("world/torso/commanded", values["pose"], (40, 120, 255))
        if values.get("operator_pose") is not None:
            self._arms("world/operator/received", values["operator_pose"], (255, 80, 80))
        self.rec.log("signals/source", rr.Scalars([SOURCE_IDS[values["source"]]]))
        self.rec.log("signals/style", rr.BarChart(np.asarray(values["style"], dtype=np.float32)))
        self.rec.log("signals/pose", rr.Scalars(np.asarray(values["pose"], dtype=np.float64)))
        self.rec.log("timing/tick_ms", rr.Scalars([values["tick_ms"]]))
        if values.get("neck") is not None:  # the neck's command, and the operator's head when a frame carried it
            self.rec.log("head/commanded", rr.Scalars(np.asarray(values["neck"], dtype=np.float64)))
        if values.get("operator_head") is not None:
            self.rec.log("head/operator", rr.Scalars(np.asarray(values["operator_head"], dtype=np.float64)))
        for stage, ms in (values.get("stages_ms") or {}).items():
            self.rec.log(f"timing/{stage}_ms", rr.Scalars([ms]))
        if values.get("search_ms") is not None:
            self.rec.log("search/ms", rr.Scalars([values["search_ms"]]))
            self.rec.log("search/fitness", rr.Scalars([values["search_fitness"]]))
        for name, count in (values.get("safety") or {}).items():
            self.rec.log(f"safety/{name}", rr.Scalars([count]))
        if self.links is not None and tick % 3 == 0:  # 10 Hz is enough to watch
            self.links.log(rr, self.rec)
        if self.camera is not None and values.get("qpos") is not None:
            self.camera.offer(tick, values["qpos"])

    def event(self, tick: int, text: str, level: str = "INFO") -> None:
        """A text event on the tick timeline."""
        self.rec.set_time("tick", sequence=tick)
        self.rec.log("events", self.rr.TextLog(text, level=level))

    def close(self) -> None:
        """Flush to disk (and stop serving)."""
        if self.camera is not None:
            self.camera.close()
        self.rec.flush()
        self.rec.disconnect()
        if self.server is not None:
            self.server.close()


def make_recorder(mode: str, path: Path | None, boundary: Box, view: ViewConfig = ViewConfig(),
                  robot: SimRobot | None = None) -> Recorder:
    """`off`, `file` (to `path`), `spawn`, or `connect ADDR`; with `view` web, the live page beside it."""
    if mode == "off" and view.view == "off":
        return Recorder()
    return RerunRecorder(mode, path, boundary, view, robot)


def render_video(qpos: list[np.ndarray], path: Path, tick_hz: float, every: int = 2, robot_name: str = "plbm_bot",
                 progress: Any = None) -> Path:
    """Replay the recorded joint angles offscreen into an .mp4 (front and side views), one frame per `every` ticks.

    Rendering after the session keeps the renderer (software, about 30 frames a second here) out of the control
    loop.
    """
    import cv2

    sim = SimRobot(robot_name, tick_hz)
    path.parent.mkdir(parents=True, exist_ok=True)
    fourcc = cv2.VideoWriter_fourcc(*"mp4v")  # type: ignore[attr-defined]
    writer = cv2.VideoWriter(str(path), fourcc, tick_hz / every, (640, 240))
    try:
        frames = qpos[::every]
        marks = {round(len(frames) * f) for f in (0.25, 0.5, 0.75)}
        for k, q in enumerate(frames):
            if progress is not None and k in marks:
                progress(k / len(frames))
            sim.place(q)
            frame = np.concatenate([sim.render("front"), sim.render("side")], axis=1)
            writer.write(np.ascontiguousarray(frame[:, :, ::-1]))
    finally:
        writer.release()
        sim.close()
    return path
