"""The live actor-stream protocol: message schema, joint layouts, validation, completion.

Everything here is plain NumPy and pure (except :class:`ActorCompleter`, which keeps the last
good joint values of one stream). Wire format and examples: ``PROTOCOL.md`` next to this file.

Messages are JSON text frames. Client -> server:

* ``{"type": "actor", "t": 12.033, "layout": "smpl22", "up": "z_up",
  "joints": [[x, y, z], ...] | {"name": [x, y, z], ...}, "confidence": [c, ...] | {...}}``
* ``{"type": "prompt", "text": "two people shake hands"}`` (``null`` or ``""`` clears it)
* ``{"type": "calibrate", "mode": "auto" | "off"}`` or ``{"type": "calibrate", "up": [x, y, z],
  "floor": f}`` or ``{"type": "calibrate", "rotation": [[...]] * 3, "translation": [x, y, z]}``
  (the floor and up direction of the client's frame: re-estimate, none, or given)
* ``{"type": "ping"}``

Server -> client: ``hello`` (on connect), ``frame`` (30 Hz), ``error``, ``prompt``,
``calibration``, ``pong``.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass

import numpy as np

from humanx_jax.data.bvh import CMU_ASF_MAP
from humanx_jax.data.ops import Y_UP_TO_Z_UP_MATRIX
from humanx_jax.skeleton import FPS, JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, standing_pose

PROTOCOL_VERSION = 1
# A message longer than this is answered with an error (connection kept); one longer than
# HARD_MAX_MESSAGE_BYTES is refused by the WebSocket layer (close code 1009).
MAX_MESSAGE_BYTES = 64 * 1024
HARD_MAX_MESSAGE_BYTES = 1024 * 1024
MAX_ABS_COORD = 100.0  # metres; a coordinate beyond this is treated as missing
MAX_PROMPT_CHARS = 500
UP_AXES = ("z_up", "y_up")


class ProtocolError(ValueError):
    """A message that breaks the schema; ``code`` is the machine-readable error code."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


# --------------------------------------------------------------------------------------------
# Layouts: source joint names, and for each SMPL joint either a source name or
# (name_a, name_b, fraction) = the point that far along a -> b.

KINECT25_NAMES: tuple[str, ...] = (
    "SpineBase", "SpineMid", "Neck", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
    "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HipLeft", "KneeLeft", "AnkleLeft",
    "FootLeft", "HipRight", "KneeRight", "AnkleRight", "FootRight", "SpineShoulder",
    "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight",
)
# Kinect v2 / Nuitrack-style 25-joint depth-camera skeleton (Kinect v2 JointType order; "Left"
# is the person's own left). SpineBase sits between the hips, a little below SMPL's pelvis;
# the spine points are placed at SMPL's fractions of SpineBase -> SpineShoulder.
KINECT25_MAP: dict[str, str | tuple[str, str, float]] = {
    "pelvis": ("SpineBase", "SpineMid", 0.15),
    "L_hip": "HipLeft", "R_hip": "HipRight",
    "spine1": ("SpineBase", "SpineMid", 0.5),
    "L_knee": "KneeLeft", "R_knee": "KneeRight",
    "spine2": "SpineMid",
    "L_ankle": "AnkleLeft", "R_ankle": "AnkleRight",
    "spine3": ("SpineMid", "SpineShoulder", 0.45),
    "L_foot": "FootLeft", "R_foot": "FootRight",
    "neck": ("SpineShoulder", "Neck", 0.5),
    "L_collar": ("SpineShoulder", "ShoulderLeft", 0.45),
    "R_collar": ("SpineShoulder", "ShoulderRight", 0.45),
    "head": "Head",
    "L_shoulder": "ShoulderLeft", "R_shoulder": "ShoulderRight",
    "L_elbow": "ElbowLeft", "R_elbow": "ElbowRight",
    "L_wrist": "WristLeft", "R_wrist": "WristRight",
}

# CMU BVH joint names (amc2bvh / the CMU captures in shared/data/cmu), mapped as the BVH loader
# does (humanx_jax.data.bvh.CMU_ASF_MAP).
CMU_BVH_NAMES: tuple[str, ...] = tuple(sorted({
    n for v in CMU_ASF_MAP.values() for n in ((v,) if isinstance(v, str) else v[:2])}))


@dataclass(frozen=True)
class Layout:
    """A named joint layout: ``names`` (the order of a list-form ``joints``) and ``smpl_map``."""
    name: str
    names: tuple[str, ...]
    smpl_map: dict

    @property
    def index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.names)}


LAYOUTS: dict[str, Layout] = {
    "smpl22": Layout("smpl22", JOINT_NAMES, {n: n for n in JOINT_NAMES}),
    "kinect25": Layout("kinect25", KINECT25_NAMES, KINECT25_MAP),
    "cmu_bvh": Layout("cmu_bvh", CMU_BVH_NAMES, CMU_ASF_MAP),
}


def _gather(layout: Layout, pos: np.ndarray, conf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Source (N, 3) positions and (N,) confidences -> SMPL (22, 3) and (22,) confidences.

    A point along a bone takes the smaller confidence of its two ends.
    """
    idx = layout.index
    out = np.zeros((NUM_JOINTS, 3), np.float64)
    c = np.zeros(NUM_JOINTS, np.float64)
    for name, entry in layout.smpl_map.items():
        k = JOINT_INDEX[name]
        if isinstance(entry, str):
            out[k], c[k] = pos[idx[entry]], conf[idx[entry]]
        else:
            a, b, f = idx[entry[0]], idx[entry[1]], float(entry[2])
            out[k] = (1.0 - f) * pos[a] + f * pos[b]
            c[k] = min(conf[a], conf[b])
    return out, c


@dataclass(frozen=True)
class ActorMessage:
    """A validated actor frame: ``t`` client timestamp (s), ``joints`` (22, 3) Z-up metres with
    NaN rows where missing, ``confidence`` (22,) in [0, 1] (0 = missing)."""
    t: float
    joints: np.ndarray
    confidence: np.ndarray


def _as_float(x) -> float:
    """A JSON number -> float; integers too large for a float become NaN (a missing value)."""
    try:
        return float(x)
    except OverflowError:
        return float("nan")


def _number_array(value, what: str, n: int, width: int | None, names: tuple[str, ...] | None,
                  fill: float) -> np.ndarray:
    """A JSON list (or, with ``names``, a name->value dict) -> float array (n,) or (n, width).

    ``None`` entries and unknown-to-the-dict joints become ``fill``; anything else that is not a
    number raises ProtocolError.
    """
    shape = (n,) if width is None else (n, width)
    out = np.full(shape, fill, np.float64)
    if isinstance(value, dict):
        if names is None:
            raise ProtocolError("schema", f"{what} must be a list")
        index = {nm: i for i, nm in enumerate(names)}
        unknown = sorted(set(value) - set(index))
        if unknown:
            raise ProtocolError("schema", f"{what}: unknown joint names {unknown[:5]}; "
                                          f"this layout has {list(names)}")
        items = [(index[k], v) for k, v in value.items()]
    elif isinstance(value, list):
        if len(value) != n:
            raise ProtocolError("schema", f"{what} has {len(value)} entries; the layout has {n}")
        items = list(enumerate(value))
    else:
        raise ProtocolError("schema", f"{what} must be a list or an object, got "
                                      f"{type(value).__name__}")
    for i, v in items:
        if v is None:
            continue
        if width is None:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ProtocolError("schema", f"{what}[{i}] must be a number or null")
            out[i] = _as_float(v)
        else:
            if not (isinstance(v, list) and len(v) == width):
                raise ProtocolError("schema",
                                    f"{what}[{i}] must be a list of {width} numbers or null")
            for j, x in enumerate(v):
                if x is None:
                    out[i, j] = np.nan
                elif isinstance(x, bool) or not isinstance(x, (int, float)):
                    raise ProtocolError("schema", f"{what}[{i}][{j}] must be a number or null")
                else:
                    out[i, j] = _as_float(x)
    return out


def parse_actor(msg: dict) -> ActorMessage:
    """Validate an ``actor`` message (a decoded JSON object) -> :class:`ActorMessage`.

    Non-finite or absurd (> MAX_ABS_COORD m) coordinates and non-positive confidences mark the
    joint missing (they are data faults, not schema errors). Raises ProtocolError on schema faults.
    """
    t = msg.get("t")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(_as_float(t)):
        raise ProtocolError("schema", "actor.t must be a finite number (seconds)")
    layout_name = msg.get("layout", "smpl22")
    if layout_name not in LAYOUTS:
        raise ProtocolError("schema", f"unknown layout {layout_name!r}; have {sorted(LAYOUTS)}")
    layout = LAYOUTS[layout_name]
    up = msg.get("up", "z_up")
    if up not in UP_AXES:
        raise ProtocolError("schema", f"actor.up must be one of {list(UP_AXES)}, got {up!r}")
    if "joints" not in msg:
        raise ProtocolError("schema", "actor message without 'joints'")
    n = len(layout.names)
    pos = _number_array(msg["joints"], "actor.joints", n, 3, layout.names, np.nan)
    conf_in = msg.get("confidence")
    conf = (np.ones(n) if conf_in is None else
            _number_array(conf_in, "actor.confidence", n, None, layout.names,
                          0.0 if isinstance(conf_in, dict) else 1.0))
    if isinstance(msg["joints"], dict) and conf_in is None:
        conf = np.array([1.0 if nm in msg["joints"] else 0.0 for nm in layout.names])
    conf = np.where(np.isfinite(conf), np.clip(conf, 0.0, 1.0), 0.0)
    bad = ~np.isfinite(pos).all(axis=1) | (np.abs(np.nan_to_num(pos)) > MAX_ABS_COORD).any(axis=1)
    conf[bad] = 0.0
    pos[bad] = 0.0
    if up == "y_up":
        pos = pos @ Y_UP_TO_Z_UP_MATRIX.T.astype(np.float64)
    joints, c = _gather(layout, pos, conf)
    joints[c <= 0.0] = np.nan
    return ActorMessage(_as_float(t), joints.astype(np.float32), c.astype(np.float32))


def parse_prompt(msg: dict) -> str | None:
    text = msg.get("text")
    if text is None:
        return None
    if not isinstance(text, str):
        raise ProtocolError("schema", "prompt.text must be a string or null")
    if len(text) > MAX_PROMPT_CHARS:
        raise ProtocolError("schema", f"prompt.text is {len(text)} characters; "
                                      f"limit {MAX_PROMPT_CHARS}")
    return text.strip() or None


def parse_calibrate(msg: dict):
    """Validate a ``calibrate`` message -> "auto" | "off" | a manual calibration.Calibration.
    Raises ProtocolError("schema") on anything else."""
    from humanx_jax import calibration as C

    mode = msg.get("mode")
    given = {k: msg[k] for k in ("up", "floor", "rotation", "translation") if k in msg}
    if mode is not None:
        if mode not in ("auto", "off") or given:
            raise ProtocolError("schema", "calibrate: 'mode' must be 'auto' or 'off' (and comes "
                                          "without up/floor/rotation/translation)")
        return mode
    if not given:
        raise ProtocolError("schema", "calibrate needs 'mode' ('auto' or 'off'), 'up' and "
                                      "'floor', or 'rotation' and 'translation'")
    for k, v in given.items():   # numbers only (no strings, booleans or nulls)
        flat = np.asarray(v, dtype=object).reshape(-1) if isinstance(v, list) else [v]
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in flat):
            raise ProtocolError("schema", f"calibrate.{k} must hold numbers")
    try:
        return C.from_dict(given)
    except ValueError as e:
        raise ProtocolError("schema", f"calibrate: {e}") from None


def decode(raw) -> dict:
    """A raw WebSocket message -> a JSON object with a known ``type``; ProtocolError otherwise."""
    if isinstance(raw, (bytes, bytearray)):
        raise ProtocolError("binary", "binary messages are not accepted; send JSON text")
    if len(raw) > MAX_MESSAGE_BYTES:
        raise ProtocolError("too_large", f"message of {len(raw)} bytes; limit {MAX_MESSAGE_BYTES}")
    try:
        msg = json.loads(raw)
    except (json.JSONDecodeError, RecursionError) as e:
        raise ProtocolError("bad_json", f"not valid JSON: {e}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("schema", "a message must be a JSON object")
    if msg.get("type") not in ("actor", "prompt", "calibrate", "ping"):
        raise ProtocolError("schema", f"unknown message type {msg.get('type')!r}; "
                                      "expected 'actor', 'prompt', 'calibrate' or 'ping'")
    return msg


def error_message(code: str, message: str) -> str:
    return json.dumps({"type": "error", "code": code, "message": message})


def hello_message() -> dict:
    return {"type": "hello", "protocol": PROTOCOL_VERSION, "fps": FPS,
            "joint_names": list(JOINT_NAMES),
            "layouts": {k: list(v.names) for k, v in LAYOUTS.items()},
            "up": list(UP_AXES), "max_message_bytes": MAX_MESSAGE_BYTES}


# --------------------------------------------------------------------------------------------
# Completion of missing joints.

_LEGS = (1, 2, 4, 5, 7, 8, 10, 11)
_LOWER_LEGS = (4, 5, 7, 8, 10, 11)


@functools.cache
def _standing() -> np.ndarray:
    """skeleton.standing_pose at the origin facing +X, computed once on first use (not at
    import, which would start JAX's backend before ``serve`` can configure it). -> (22, 3)
    float64."""
    return np.asarray(standing_pose((0.0, 0.0), 0.0), np.float64)


def _yaw_of(j: np.ndarray, ok: np.ndarray) -> float | None:
    """Facing yaw (0 = +X) from whichever left/right pairs are present; None if none is."""
    across = np.zeros(3)
    for a, b in ((1, 2), (16, 17), (13, 14)):
        if ok[a] and ok[b]:
            across += j[a] - j[b]
    fwd = np.array([across[1], -across[0]])  # across x up
    if np.linalg.norm(fwd) < 1e-6:
        return None
    return float(np.arctan2(fwd[1], fwd[0]))


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class ActorCompleter:
    """Turns validated frames with missing joints into complete, finite (22, 3) frames.

    Rules, in order (documented in PROTOCOL.md):
    1. pelvis missing: the hip midpoint (raised by the rest-pose hip->pelvis offset) if both hips
       are present, else the last good pelvis moved with the neck/spine (keeping their last
       offset), else the last good pelvis;
    2. any other missing joint that was seen before: its last good position relative to the
       pelvis, in the body's heading frame (so it turns and moves with the body);
    3. never seen: from the standing pose under the pelvis facing the current heading — legs
       keep their standing heights (feet on the floor), the rest moves with the pelvis.
    A frame with nothing usable (no pelvis and nothing to derive it from, before any good frame)
    gives None.
    """

    def __init__(self):
        self.reset()

    def reset(self):
        self.rel: np.ndarray | None = None      # (22, 3) last good joint - pelvis, heading frame
        self.seen = np.zeros(NUM_JOINTS, bool)
        self.pelvis: np.ndarray | None = None
        self.yaw = 0.0
        self.neck_off: np.ndarray | None = None  # last good neck - pelvis (world)

    def complete(self, joints: np.ndarray, confidence: np.ndarray) -> np.ndarray | None:
        """joints (22, 3) with NaN rows where missing, confidence (22,) -> (22, 3) float32 or
        None."""
        j = np.asarray(joints, np.float64).copy()
        ok = (np.asarray(confidence) > 0.0) & np.isfinite(j).all(axis=1)
        yaw = _yaw_of(j, ok)
        if yaw is not None:
            self.yaw = yaw
        if not ok[0]:
            if ok[1] and ok[2]:
                j[0] = 0.5 * (j[1] + j[2]) + np.array([0.0, 0.0, 0.09])
            elif self.pelvis is not None and self.neck_off is not None and ok[12]:
                j[0] = j[12] - self.neck_off
            elif self.pelvis is not None:
                j[0] = self.pelvis
            else:
                return None
        else:
            if ok[12]:
                self.neck_off = j[12] - j[0]
        pelvis = j[0]
        Rz = _rot_z(self.yaw)
        rel_now = (j - pelvis) @ Rz  # heading frame: R^T (j - p), row-vector form
        stand = _standing()
        stand_rel = stand - stand[0]
        for k in range(1, NUM_JOINTS):
            if ok[k]:
                continue
            if self.seen[k] and self.rel is not None:
                j[k] = pelvis + Rz @ self.rel[k]
            else:
                j[k] = pelvis + Rz @ stand_rel[k]
                if k in _LOWER_LEGS:
                    j[k, 2] = stand[k, 2]
        if self.rel is None:
            self.rel = np.zeros((NUM_JOINTS, 3))
        self.rel[ok] = rel_now[ok]
        self.seen |= ok
        self.pelvis = pelvis.copy()
        out = j.astype(np.float32)
        if not np.isfinite(out).all():  # cannot happen by construction; never emit NaN
            return None
        return out
