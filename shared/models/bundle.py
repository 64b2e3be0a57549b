"""The models a process loads together: the gesture encoder and decoder, and the face encoder."""

from __future__ import annotations

import json
from dataclasses import dataclass

from shared.models.checkpoint import WEIGHTS_DIR, CheckpointError, resolve
from shared.models.decoder import Decoder
from shared.models.encoder import Encoder

DEFAULTS_FILE = WEIGHTS_DIR / "default.json"


def default_names() -> dict[str, str]:
    """Which shipped checkpoints `default` means: {"gesture": name, "face": name}."""
    try:
        return json.loads(DEFAULTS_FILE.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{DEFAULTS_FILE}: cannot read the default checkpoint names ({exc})") from exc


@dataclass
class Models:
    """Gesture encoder + decoder (a pair trained together) and the face encoder."""

    gesture_encoder: Encoder
    decoder: Decoder
    face_encoder: Encoder
    anchored: Decoder | None = None  # the decoder trained for anchored decoding, when one ships beside the pair

    @classmethod
    def load(cls, gesture: str = "default", face: str = "default") -> Models:
        """Load by shipped name (`default`, `synthetic`, `bandai`, ...) or by path prefix (`runs/train/gesture`)."""
        names = default_names() if "default" in (gesture, face) else {}
        g = names["gesture"] if gesture == "default" else gesture
        f = names["face"] if face == "default" else face
        enc = Encoder.from_checkpoint(g)
        dec = Decoder.from_checkpoint(g)
        if dec.config.n_style != enc.style_size:
            raise CheckpointError(f"decoder {g!r} expects styles of {dec.config.n_style}, encoder gives "
                                  f"{enc.style_size}: they were not trained together")
        anchored = None
        if resolve(f"{g}.anchored", ".decoder.npz").exists():
            anchored = Decoder.from_checkpoint(f"{g}.anchored")
            if anchored.config.n_style != enc.style_size:
                raise CheckpointError(f"anchored decoder {g!r}.anchored expects styles of {anchored.config.n_style}, "
                                      f"the encoder gives {enc.style_size}")
        return cls(enc, dec, Encoder.from_checkpoint(f), anchored)
