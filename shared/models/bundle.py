"""The models a process loads together: the gesture encoder and decoder, and the face encoder."""

from __future__ import annotations

import json
import re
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
    names: tuple[str, str] = ("", "")  # the gesture and face checkpoints' names as given (after `default`)

    def provenance(self) -> str:
        """Which weights run and what they were trained on, in words."""
        def origin(name: str) -> str:
            return "shipped with the project" if "/" not in name and "\\" not in name else f"from {name}"

        data = str(self.decoder.meta.get("data", "unknown data"))
        real = re.search(r"(\d+) real clips", data)
        synthetic = re.search(r"synthetic gesture corpus \(seed \d+, (\d+) clips\)", data)
        parts = []
        if synthetic:
            parts.append(f"{synthetic.group(1)} clips of the built-in synthetic gestures")
        if real:
            parts.append(f"{real.group(1)} motion-capture clips")
        trained = " and ".join(parts) or data
        note = self.decoder.meta.get("licence_note")
        face = str(getattr(self.face_encoder, "meta", {}).get("data", "unknown data"))
        return (f"gesture models {self.names[0]!r} ({origin(self.names[0])}), trained on {trained}"
                + (f"; {note}" if note else "") + f"; face model {self.names[1]!r}, trained on {face}; "
                "nothing is read from a data folder at run time")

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
        # a pair's own anchored decoder, else its decoder's origin's (a repooled pair keeps the decoders it came with)
        origin = dec.meta.get("decoder_from")
        tried = (g, *([str(origin)] if origin else []))
        found = [n for n in tried if resolve(f"{n}.anchored", ".decoder.npz").exists()]
        if found:
            anchored = Decoder.from_checkpoint(f"{found[0]}.anchored")
            if anchored.config.n_style != enc.style_size:
                raise CheckpointError(f"anchored decoder {found[0]!r}.anchored expects styles of "
                                      f"{anchored.config.n_style}, the encoder gives {enc.style_size}")
        return cls(enc, dec, Encoder.from_checkpoint(f), anchored, (g, f))
