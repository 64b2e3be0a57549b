"""Recording a robot session: rerun logging (the one module that touches rerun; a `.rrd` file by default, never a
viewer in tests) and the video rendered from the executed joint angles after the session."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from robot_server.sim import SimRobot
from shared.boundary import Box
from shared.features import DEFAULT_GEOMETRY, arm_points

SOURCE_IDS = {"fresh": 0, "last": 1, "recalled": 2, "rest": 3}


class Recorder:
    """Does nothing: `--rerun off`."""

    path: Path | None = None

    def tick(self, tick: int, **values: Any) -> None:
        """Log one tick."""

    def event(self, tick: int, text: str, level: str = "INFO") -> None:
        """Log an event (a loss, a takeover, a reject)."""

    def close(self) -> None:
        """Flush and close."""


class RerunRecorder(Recorder):
    """Logs to a `.rrd` file (`file`), a spawned viewer (`spawn`) or a running one (`connect ADDR`)."""

    def __init__(self, mode: str, path: Path | None, boundary: Box) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream("plbm-robot")
        kind, _, arg = mode.partition(" ")
        if kind == "file":
            assert path is not None
            path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(path))
            self.path = path
        elif kind == "spawn":
            self.rec.spawn()
        elif kind == "connect":
            self.rec.connect_grpc(arg or "rerun+http://127.0.0.1:9876/proxy")
        lo, hi = np.asarray(boundary.lower_m), np.asarray(boundary.upper_m)
        self.rec.log("world/boundary", rr.Boxes3D(centers=[(lo + hi) / 2], half_sizes=[(hi - lo) / 2],
                                                  colors=[(255, 160, 0)]), static=True)

    def _arms(self, entity: str, pose: np.ndarray, color: tuple[int, int, int]) -> None:
        pts = arm_points(pose, DEFAULT_GEOMETRY)  # (arm, 4, 3)
        self.rec.log(entity, self.rr.LineStrips3D(list(pts), colors=[color, color], radii=0.01))

    def tick(self, tick: int, **values: Any) -> None:
        """Operator pose when sent, decoded pose, style, source, search statistics."""
        rr = self.rr
        self.rec.set_time("tick", sequence=tick)
        self._arms("world/commanded", values["pose"], (40, 120, 255))
        if values.get("operator_pose") is not None:
            self._arms("world/operator", values["operator_pose"], (255, 80, 80))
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

    def event(self, tick: int, text: str, level: str = "INFO") -> None:
        """A text event on the tick timeline."""
        self.rec.set_time("tick", sequence=tick)
        self.rec.log("events", self.rr.TextLog(text, level=level))

    def close(self) -> None:
        """Flush to disk."""
        self.rec.flush()
        self.rec.disconnect()


def make_recorder(mode: str, path: Path | None, boundary: Box) -> Recorder:
    """`off`, `file` (to `path`), `spawn`, or `connect ADDR`."""
    if mode == "off":
        return Recorder()
    return RerunRecorder(mode, path, boundary)


def render_video(qpos: list[np.ndarray], path: Path, tick_hz: float, every: int = 2, robot_name: str = "plbm_bot"
                 ) -> Path:
    """Replay the recorded joint angles offscreen into an .mp4 (front and side views), one frame per `every` ticks.

    Rendering after the session keeps the (software, ~20 fps) renderer out of the control loop.
    """
    import cv2
    import mujoco

    sim = SimRobot(robot_name, tick_hz)
    path.parent.mkdir(parents=True, exist_ok=True)
    fourcc = cv2.VideoWriter_fourcc(*"mp4v")  # type: ignore[attr-defined]
    writer = cv2.VideoWriter(str(path), fourcc, tick_hz / every, (640, 240))
    try:
        for q in qpos[::every]:
            sim.data.qpos[sim.qpos_adr] = q
            mujoco.mj_forward(sim.model, sim.data)
            frame = np.concatenate([sim.render("front"), sim.render("side")], axis=1)
            writer.write(np.ascontiguousarray(frame[:, :, ::-1]))
    finally:
        writer.release()
        sim.close()
    return path
