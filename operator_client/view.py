"""The operator's live page: rerun's web viewer (a `rerun --serve-web` child of the client), showing the camera with
the tracked skeleton and face over it, the head's angles, the tracking time and what the robot says back (the one
module of the client that touches rerun)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from shared.rerun_web import RerunWebServer
from shared.tracking.landmarks import POSE_JOINTS, Landmarks
from shared.tracking.stream import Tracked


@dataclass(frozen=True)
class OperatorViewConfig:
    """The operator's live page."""

    view: Literal["off", "web"] = "off"  # web: serve the page and print its URL (a camera or video source)
    view_host: str = "127.0.0.1"  # where the page and its data are served (loopback by default)
    view_port: int = 9092  # the page's port (the robot's default is 9090); its data stream takes the next one
    view_image_hz: float = 5.0  # camera images sent to the page per second (the skeleton goes with every frame)
    view_image_width: int = 320  # their width [pixels]: sent raw (a browser's software decoder falls behind JPEGs)


def blueprint() -> Any:
    """The camera with what was tracked first and largest; the head and the tracking time beside it."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial2DView(origin="camera", name="Camera and tracked skeleton"),
        rrb.Vertical(rrb.TimeSeriesView(origin="head", name="Head yaw, pitch [rad]"),
                     rrb.TimeSeriesView(origin="timing", name="Tracking [ms]"),
                     rrb.TextDocumentView(origin="robot", name="What the robot says")),
        column_shares=[3, 2]), collapse_panels=True)


class OperatorView:
    """Serves the page and logs each tracked image's results (called on the tracker's thread)."""

    def __init__(self, cfg: OperatorViewConfig, log_dir: Path) -> None:
        import rerun as rr

        self.rr, self.cfg = rr, cfg
        self.rec = rr.RecordingStream("plbm-operator")
        self.server = RerunWebServer(cfg.view_host, cfg.view_port, log_dir / "operator-viewer.log", memory="128MiB")
        self.rec.set_sinks(rr.GrpcSink(self.server.grpc_uri), default_blueprint=blueprint())
        self.url = self.server.url
        self._last_image_s = -np.inf
        self._index = 0  # the newest image's frame

    def frame(self, index: int, image: np.ndarray, landmarks: Landmarks, tracked: Tracked | None,
              track_ms: float) -> None:
        """One tracked image (BGR, as tracked) and what was found in it."""
        import cv2

        from operator_client.camera import BONES

        rr, rec = self.rr, self.rec
        rec.set_time("frame", sequence=index)
        self._index = index
        now = time.monotonic()
        h, w = image.shape[:2]
        scale = self.cfg.view_image_width / w
        if now - self._last_image_s >= 1.0 / self.cfg.view_image_hz:
            self._last_image_s = now
            small = cv2.resize(image, (self.cfg.view_image_width, round(h * scale)), interpolation=cv2.INTER_AREA)
            rec.log("camera/image", rr.Image(np.ascontiguousarray(small[:, :, ::-1])))
        w, h = w * scale, h * scale  # the drawings on the image's scale
        if landmarks.pose_image is not None:
            px = {name: landmarks.pose_image[i, :2] * (w, h) for name, i in POSE_JOINTS.items()}
            rec.log("camera/skeleton", rr.LineStrips2D([[px[a], px[b]] for a, b in BONES], radii=2.0,
                                                       colors=[(80, 220, 80) if "Left" in a + b else (255, 140, 60)
                                                               for a, b in BONES]))
        else:
            rec.log("camera/skeleton", rr.Clear(recursive=False))
        if tracked is not None and tracked.face is not None:
            rec.log("camera/face", rr.Points2D(tracked.face * scale, radii=0.7, colors=(255, 255, 0)))
        if tracked is not None and tracked.head is not None:
            rec.log("head/yaw", rr.Scalars([tracked.head[0]]))
            rec.log("head/pitch", rr.Scalars([tracked.head[1]]))
        rec.log("timing/track_ms", rr.Scalars([track_ms]))

    def robot(self, parts: list[str]) -> None:
        """What the robot says back (`RobotWatch.parts`), a clause a row of a document the page wraps to its width
        (a text log's rows are cut at the view's edge), at the newest image's frame (the page's timeline; this
        thread's own time, the tracker's thread keeps its): the page shows the newest, the timeline the ones before."""
        self.rec.set_time("frame", sequence=self._index)
        text = f"As of {time.strftime('%H:%M:%S')}:\n\n" + "\n".join(f"- {p}" for p in parts)
        self.rec.log("robot", self.rr.TextDocument(text, media_type=self.rr.MediaType.MARKDOWN))

    def close(self) -> None:
        """Stop serving."""
        self.rec.flush()
        self.rec.disconnect()
        self.server.close()
