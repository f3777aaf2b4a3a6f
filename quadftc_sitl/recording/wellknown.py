"""Foxglove's well-known channels of a flight: the 3D panel's transforms and scene, the Log panel.

Generated from the frames a recorder (or the live server) already sees, so the vehicle and the
controller send nothing extra:

``/tf`` (``foxglove.FrameTransform``)
    ``world`` -> ``base_link`` (the vehicle: position and attitude) and ``world`` ->
    ``reference`` (the vehicle's position with the reference attitude), from the sim link's
    HIL_STATE_QUATERNION (the truth state the vehicle sends) and ATTITUDE_TARGET (the reference
    the controller sends back at 20 Hz of simulated time).
``/vehicle/pose`` (``foxglove.PoseInFrame``)
    the vehicle's pose in ``world``, for the plot and raw panels.
``/vehicle/scene`` (``foxglove.SceneUpdate``)
    entity ``vehicle`` in ``base_link``: a body, four arms and four rotors at their positions
    from the vehicle file, each rotor coloured by its current loss (green healthy, red dead,
    in between mixed); the motor the FDI declared failed (the controller's rows, ``fdi_motor``
    of ``logrow.FDI_FIELDS``) ringed in magenta under a text naming it and the supervisor's mode;
    entity ``reference`` in ``reference``: the same outline as a ghost.
    Frame-locked, so they follow the transforms; sent on every change of a loss and re-sent at
    :data:`SCENE_HZ` (a client that connects late, or a seek, finds a recent one).
``/log`` (``foxglove.Log``)
    every STATUSTEXT the vehicle sends its ground stations (the controller's are relayed
    through it), chunked texts joined, severity mapped (:data:`LOG_LEVEL`).

Frames: Foxglove's 3D panel is right-handed with z up (its docs, "Coordinate frames").  The
paper's frames are exactly that (world x north, y west, z up; body FLU, see ``core/vehicle.py``),
so ``world`` and ``base_link`` are the paper's frames and no axis is renamed.  MAVLink speaks
NED/FRD: a rotation q_ned = (w, x, y, z) becomes (w, x, -y, -z) in the paper frames (both
frames turned by 180 degrees about x), a NED position (n, e, d) becomes (n, -e, -d).

Rates: transforms and poses at :data:`VIEW_HZ` of *simulated* time (the data channels are at
1 kHz), the scene at :data:`SCENE_HZ`, logs as they come.

Schemas: JSON Schemas with Foxglove's names and field layouts (written here from Foxglove's
message-schema documentation; ``tests/test_foxglove.py`` checks every message against the
official SDK's own message types).  Message times are ``{"sec", "nsec"}`` as Foxglove's JSON
mapping has them.
"""
from __future__ import annotations

import json
import math

from ..core.frames import HOME_ALT_M, HOME_LAT_DEG, _DEG_PER_M_EAST, _DEG_PER_M_NORTH, HOME_LON_DEG

__all__ = ["LOG_LEVEL", "SCHEMAS", "TOPICS", "SceneView", "ned_to_world", "quat_ned_to_world"]

VIEW_HZ = 50.0
SCENE_HZ = 1.0   # the scene only changes with a loss (then it is sent at once): a keep-alive
WORLD, BODY, REFERENCE = "world", "base_link", "reference"
TF_TOPIC, POSE_TOPIC, SCENE_TOPIC, LOG_TOPIC = "/tf", "/vehicle/pose", "/vehicle/scene", "/log"
TOPICS = {TF_TOPIC: "foxglove.FrameTransform", POSE_TOPIC: "foxglove.PoseInFrame",
          SCENE_TOPIC: "foxglove.SceneUpdate", LOG_TOPIC: "foxglove.Log"}
# MAV_SEVERITY (0 emergency .. 7 debug) -> foxglove.LogLevel (1 debug, 2 info, 3 warning,
# 4 error, 5 fatal)
LOG_LEVEL = {0: 5, 1: 5, 2: 5, 3: 4, 4: 3, 5: 2, 6: 2, 7: 1}

HIL_STATE_QUATERNION_ID, ATTITUDE_TARGET_ID, STATUSTEXT_ID = 115, 83, 253

# -- schemas ----------------------------------------------------------------------------------


def _num(doc: str) -> dict:
    return {"type": "number", "description": doc}


def _obj(title: str, props: dict, doc: str = "") -> dict:
    return {"title": title, "description": doc, "type": "object", "properties": props,
            "required": list(props)}


def _time(doc: str, signed: bool = False) -> dict:
    sec = {"type": "integer"} if signed else {"type": "integer", "minimum": 0}
    return {"type": "object", "title": "duration" if signed else "time", "description": doc,
            "properties": {"sec": sec, "nsec": {"type": "integer", "minimum": 0,
                                                 "maximum": 999_999_999}}}


def _vec3(doc: str) -> dict:
    return _obj("foxglove.Vector3", {k: _num(f"{k} component") for k in "xyz"}, doc)


def _quat(doc: str) -> dict:
    return _obj("foxglove.Quaternion", {k: _num(f"{k} value") for k in "xyzw"}, doc)


def _pose(doc: str) -> dict:
    return _obj("foxglove.Pose", {"position": _vec3("Point denoting position in 3D space"),
                                  "orientation": _quat("Quaternion denoting orientation")}, doc)


def _color(doc: str) -> dict:
    return _obj("foxglove.Color", {k: _num(f"{k} value between 0 and 1") for k in "rgba"}, doc)


def _array(items: dict, doc: str) -> dict:
    return {"type": "array", "items": items, "description": doc}


def _level() -> dict:
    names = ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")
    return {"title": "foxglove.LogLevel", "description": "Log level",
            "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


def _schema(body: dict) -> dict:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **body}


_PRIMITIVE = {"type": "object", "description": "a primitive of the kind the array is named for"}
_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": _time("Timestamp of the entity"),
    "frame_id": {"type": "string", "description": "Frame of reference"},
    "id": {"type": "string", "description": "Identifier for the entity"},
    "lifetime": _time("Zero: visible until replaced or deleted", signed=True),
    "frame_locked": {"type": "boolean", "description": "Follow frame_id as it moves"},
    "metadata": _array(_obj("foxglove.KeyValuePair", {"key": {"type": "string"},
                                                      "value": {"type": "string"}}), "Metadata"),
    "arrows": _array(_PRIMITIVE, "Arrow primitives"),
    "cubes": _array(_obj("foxglove.CubePrimitive", {
        "pose": _pose("Position of the center of the cube and its orientation"),
        "size": _vec3("Size of the cube along each axis"), "color": _color("Color")}),
        "Cube primitives"),
    "spheres": _array(_PRIMITIVE, "Sphere primitives"),
    "cylinders": _array(_obj("foxglove.CylinderPrimitive", {
        "pose": _pose("Position of the center of the cylinder and its orientation"),
        "size": _vec3("Size of the cylinder's bounding box"),
        "bottom_scale": _num("0-1, ratio of the diameter of the bottom face"),
        "top_scale": _num("0-1, ratio of the diameter of the top face"),
        "color": _color("Color")}), "Cylinder primitives"),
    "lines": _array(_PRIMITIVE, "Line primitives"),
    "triangles": _array(_PRIMITIVE, "Triangle list primitives"),
    "texts": _array(_obj("foxglove.TextPrimitive", {
        "pose": _pose("Position of the center of the text box and its orientation"),
        "billboard": {"type": "boolean", "description": "Always face the camera"},
        "font_size": _num("Font size (height of one line of text)"),
        "scale_invariant": {"type": "boolean", "description": "font_size in pixels"},
        "color": _color("Color of the text"), "text": {"type": "string", "description": "Text"}}),
        "Text primitives"),
    "models": _array(_PRIMITIVE, "Model primitives"),
}, "A visual element in a 3D scene")

SCHEMAS = {
    "foxglove.FrameTransform": _schema(_obj("foxglove.FrameTransform", {
        "timestamp": _time("Timestamp of transform"),
        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
        "translation": _vec3("Translation component of the transform"),
        "rotation": _quat("Rotation component of the transform"),
    }, "A transform between two reference frames in 3D space")),
    "foxglove.PoseInFrame": _schema(_obj("foxglove.PoseInFrame", {
        "timestamp": _time("Timestamp of pose"),
        "frame_id": {"type": "string", "description": "Frame of reference for pose position "
                                                      "and orientation"},
        "pose": _pose("Pose in 3D space"),
    }, "A timestamped pose for an object or reference frame in 3D space")),
    "foxglove.SceneUpdate": _schema(_obj("foxglove.SceneUpdate", {
        "deletions": _array(_obj("foxglove.SceneEntityDeletion", {
            "timestamp": _time("Only matching entities earlier than this are deleted"),
            "type": {"title": "foxglove.SceneEntityDeletionType",
                     "oneOf": [{"title": "MATCHING_ID", "const": 0}, {"title": "ALL",
                                                                       "const": 1}]},
            "id": {"type": "string"}}), "Scene entities to delete"),
        "entities": _array(_ENTITY, "Scene entities to add or replace"),
    }, "An update to the entities displayed in a 3D scene")),
    "foxglove.Log": _schema(_obj("foxglove.Log", {
        "timestamp": _time("Timestamp of log message"), "level": _level(),
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    }, "A log message")),
}


def schema_bytes(name: str) -> bytes:
    return json.dumps(SCHEMAS[name], separators=(",", ":")).encode()


# -- frames -----------------------------------------------------------------------------------


def quat_ned_to_world(q) -> tuple[float, float, float, float]:
    """MAVLink (w, x, y, z) of FRD in NED -> (w, x, y, z) of the paper's FLU in its z-up world."""
    return (q[0], q[1], -q[2], -q[3])


def ned_to_world(n: float, e: float, d: float) -> tuple[float, float, float]:
    return (n, -e, -d)


def _stamp(ns: int) -> dict:
    ns = max(0, int(ns))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _v(x, y, z) -> dict:
    return {"x": x, "y": y, "z": z}


def _q(q) -> dict:
    return {"x": q[1], "y": q[2], "z": q[3], "w": q[0]}


def loss_color(loss: float, alpha: float = 1.0) -> dict:
    """Green (healthy) through yellow to red (loss 1: the rotor gives nothing)."""
    f = min(max(float(loss), 0.0), 1.0)
    return {"r": min(1.0, 2 * f), "g": min(1.0, 2 * (1 - f)), "b": 0.1, "a": alpha}


_IDENTITY = (1.0, 0.0, 0.0, 0.0)
_TF = ('{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":"' + WORLD + '","child_frame_id":"%s",'
       '"translation":{"x":%r,"y":%r,"z":%r},"rotation":{"x":%r,"y":%r,"z":%r,"w":%r}}')
_POSE = ('{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"' + WORLD + '","pose":{"position":'
         '{"x":%r,"y":%r,"z":%r},"orientation":{"x":%r,"y":%r,"z":%r,"w":%r}}}')


class SceneView:
    """Builds the well-known messages from the flight's state (pure: no I/O, no clock).

    ``motors``: [(x_m, y_m)] of rotors 1..4 in the body frame (FLU), from the vehicle file.
    ``emit(topic, payload_bytes, log_time_ns)`` receives each message.
    """

    def __init__(self, motors, emit, view_hz: float = VIEW_HZ, scene_hz: float = SCENE_HZ,
                 rotor_radius_m: float | None = None):
        self.motors = [(float(x), float(y)) for x, y in motors]
        arm = max((math.hypot(x, y) for x, y in self.motors), default=0.2)
        self.arm_m = arm
        self.rotor_radius_m = rotor_radius_m if rotor_radius_m is not None else 0.45 * arm
        self.emit = emit
        self.view_ns = int(1e9 / view_hz)
        self.scene_ns = int(1e9 / scene_hz)
        self.next_view = 0
        self.next_scene = 0
        self.loss = [0.0] * len(self.motors)
        self.fdi = (0, 0)   # (motor declared failed, 0 none; supervisor mode 0/1/2)
        self.position = (0.0, 0.0, 0.0)
        self.attitude = _IDENTITY
        self.reference: tuple | None = None
        self.last_ns = 0
        self.text_parts: dict[int, list[str]] = {}
        self.last_log: tuple | None = None
        self.counts = {t: 0 for t in TOPICS}

    def _out(self, topic: str, obj: dict, ns: int) -> None:
        self.counts[topic] += 1
        self.emit(topic, json.dumps(obj, separators=(",", ":"), allow_nan=False).encode(), ns)

    # -- inputs -------------------------------------------------------------------------
    def state(self, ns: int, q_ned, pos_world) -> None:
        """The vehicle's truth state at ``ns`` (simulated); publishes when a view is due."""
        if ns < self.next_view:
            if ns + self.view_ns < self.next_view:   # time went back (a new flight, a seek)
                self.next_view = self.next_scene = 0
            else:
                return
        q = quat_ned_to_world(q_ned)
        if not all(math.isfinite(v) for v in (*q, *pos_world)):
            return   # JSON has no NaN; the data channels keep the truth
        self.next_view = ns - ns % self.view_ns + self.view_ns
        self.attitude, self.position, self.last_ns = q, tuple(pos_world), ns
        self._views(ns)
        if ns >= self.next_scene:
            self.next_scene = ns - ns % self.scene_ns + self.scene_ns
            self._scene(ns)

    def state_from_hil(self, ns: int, d: dict) -> None:
        """From the JSON of a HIL_STATE_QUATERNION (lat/lon/alt back to the local frame).
        A state with a NaN (its JSON leaves the field out or holds null) is not shown."""
        q = d.get("attitude_quaternion")
        if not isinstance(q, list) or len(q) != 4 or None in q or \
                not all(isinstance(d.get(k), int) for k in ("lat", "lon", "alt")):
            return
        n = (d["lat"] * 1e-7 - HOME_LAT_DEG) / _DEG_PER_M_NORTH
        e = (d["lon"] * 1e-7 - HOME_LON_DEG) / _DEG_PER_M_EAST
        up = d["alt"] / 1000.0 - HOME_ALT_M
        self.state(ns, q, (n, -e, up))

    def reference_q(self, q_ned) -> None:
        """The reference attitude, as ATTITUDE_TARGET carries it (NED/FRD quaternion)."""
        q = quat_ned_to_world(q_ned)
        if all(math.isfinite(v) for v in q) and any(q):
            self.reference = q

    def set_loss(self, loss, ns: int) -> None:
        try:
            loss = [float(x) for x in loss][:len(self.motors)]
        except (TypeError, ValueError):
            return
        if not all(math.isfinite(x) for x in loss):
            return
        if loss != self.loss:
            self.loss = loss
            self._scene(max(ns, self.last_ns))

    def set_fdi(self, motor, mode, ns: int) -> None:
        """The FDI's decision and the supervisor's mode, from the controller's row."""
        try:
            fdi = (int(motor), int(mode))
        except (TypeError, ValueError, OverflowError):
            return
        if fdi != self.fdi and 0 <= fdi[0] <= len(self.motors):
            self.fdi = fdi
            self._scene(max(ns, self.last_ns))

    def statustext(self, ns: int, severity: int, text: str, chunk_id: int = 0,
                   chunk_seq: int = 0) -> None:
        """One STATUSTEXT; chunked ones (id != 0) are joined until a short chunk ends them."""
        if chunk_id:
            parts = self.text_parts.setdefault(chunk_id, [])
            parts.append(text)
            if len(text.encode()) >= 50:
                return   # more to come
            text = "".join(self.text_parts.pop(chunk_id))
        key = (ns, severity, text)
        if key == self.last_log:
            return   # the same STATUSTEXT sent to a second ground-station link
        self.last_log = key
        self._out(LOG_TOPIC, {"timestamp": _stamp(ns), "level": LOG_LEVEL.get(int(severity), 0),
                              "message": text, "name": "vehicle", "file": "", "line": 0}, ns)

    # -- outputs ------------------------------------------------------------------------
    def _tf(self, child: str, q, ns: int) -> dict:
        return {"timestamp": _stamp(ns), "parent_frame_id": WORLD, "child_frame_id": child,
                "translation": _v(*self.position), "rotation": _q(q)}

    def _pose(self, ns: int) -> dict:
        return {"timestamp": _stamp(ns), "frame_id": WORLD,
                "pose": {"position": _v(*self.position), "orientation": _q(self.attitude)}}

    def _views(self, ns: int) -> None:
        # the bytes json.dumps(self._tf(...)) / json.dumps(self._pose(...)) give (compact
        # separators; floats as repr), formatted from templates: 50 times a simulated second
        sec, nsec = (ns // 1_000_000_000, ns % 1_000_000_000) if ns > 0 else (0, 0)
        x, y, z = (float(v) for v in self.position)
        w, qx, qy, qz = (float(v) for v in self.attitude)
        emit, counts = self.emit, self.counts
        emit(TF_TOPIC, (_TF % (sec, nsec, BODY, x, y, z, qx, qy, qz, w)).encode(), ns)
        counts[TF_TOPIC] += 1
        if self.reference is not None:
            rw, rx, ry, rz = (float(v) for v in self.reference)
            emit(TF_TOPIC, (_TF % (sec, nsec, REFERENCE, x, y, z, rx, ry, rz, rw)).encode(), ns)
            counts[TF_TOPIC] += 1
        emit(POSE_TOPIC, (_POSE % (sec, nsec, x, y, z, qx, qy, qz, w)).encode(), ns)
        counts[POSE_TOPIC] += 1

    def entity(self, eid: str, frame: str, ns: int, ghost: bool) -> dict:
        """The vehicle outline in ``frame``: body, arms and rotors (coloured by loss unless a
        ghost)."""
        a = 0.25 if ghost else 1.0
        grey = {"r": 0.6, "g": 0.6, "b": 0.7, "a": a} if ghost else \
            {"r": 0.25, "g": 0.25, "b": 0.28, "a": 1.0}
        body = 0.35 * self.arm_m
        cubes = [{"pose": {"position": _v(0.0, 0.0, 0.0), "orientation": _q(_IDENTITY)},
                  "size": _v(body, body, 0.3 * body), "color": grey}]
        cylinders = []
        rr = self.rotor_radius_m
        for i, (x, y) in enumerate(self.motors):
            yaw = math.atan2(y, x)
            q_arm = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
            L = math.hypot(x, y)
            cubes.append({"pose": {"position": _v(x / 2, y / 2, 0.0), "orientation": _q(q_arm)},
                          "size": _v(L, 0.08 * self.arm_m, 0.05 * self.arm_m), "color": grey})
            color = {"r": 0.6, "g": 0.6, "b": 0.7, "a": a} if ghost else \
                loss_color(self.loss[i] if i < len(self.loss) else 0.0, 0.85)
            cylinders.append({"pose": {"position": _v(x, y, 0.05 * self.arm_m),
                                       "orientation": _q(_IDENTITY)},
                              "size": _v(2 * rr, 2 * rr, 0.02 * self.arm_m),
                              "bottom_scale": 1.0, "top_scale": 1.0, "color": color})
        meta = [] if ghost else [{"key": f"motor{i + 1}_loss", "value": f"{x:g}"}
                                 for i, x in enumerate(self.loss)]
        texts = []
        m, mode = self.fdi
        if m and not ghost:   # the FDI's failed motor: a magenta ring round it, a label above
            x, y = self.motors[m - 1]
            cylinders.append({"pose": {"position": _v(x, y, 0.04 * self.arm_m),
                                       "orientation": _q(_IDENTITY)},
                              "size": _v(2.6 * rr, 2.6 * rr, 0.01 * self.arm_m),
                              "bottom_scale": 1.0, "top_scale": 1.0,
                              "color": {"r": 1.0, "g": 0.0, "b": 1.0, "a": 0.6}})
            label = f"FDI: motor {m} failed" + {1: ", reallocated", 2: ", relaxed hover"}.get(
                mode, "")
            texts.append({"pose": {"position": _v(x, y, 0.5 * self.arm_m),
                                   "orientation": _q(_IDENTITY)},
                          "billboard": True, "font_size": 14.0, "scale_invariant": True,
                          "color": {"r": 1.0, "g": 0.0, "b": 1.0, "a": 1.0}, "text": label})
            meta += [{"key": "fdi_motor", "value": str(m)}, {"key": "fdi_mode", "value":
                                                             str(mode)}]
        return {"timestamp": _stamp(ns), "frame_id": frame, "id": eid,
                "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": True, "metadata": meta,
                "arrows": [], "cubes": cubes, "spheres": [], "cylinders": cylinders,
                "lines": [], "triangles": [], "texts": texts, "models": []}

    def _scene(self, ns: int) -> None:
        ents = [self.entity("vehicle", BODY, ns, ghost=False)]
        if self.reference is not None:
            ents.append(self.entity("reference", REFERENCE, ns, ghost=True))
        self._out(SCENE_TOPIC, {"deletions": [], "entities": ents}, ns)


class FrameWatch:
    """Feeds a :class:`SceneView` from recorded traffic: ``watch[(link, direction)]`` maps a
    message id to the callback given that message's JSON bytes and its simulated time."""

    def __init__(self, view: SceneView):
        self.view = view
        loads = json.loads

        def hil(payload: bytes, ns: int) -> None:
            if ns >= view.next_view or ns + view.view_ns < view.next_view:
                view.state_from_hil(ns, loads(payload))

        def target(payload: bytes, ns: int) -> None:
            q = loads(payload).get("q")
            if isinstance(q, list) and len(q) == 4 and None not in q:
                view.reference_q(q)

        def text(payload: bytes, ns: int) -> None:
            d = loads(payload)
            view.statustext(ns, d.get("severity", 6), d.get("text", ""), d.get("id", 0),
                            d.get("chunk_seq", 0))

        self.watch = {("sim", "tx"): {HIL_STATE_QUATERNION_ID: hil},
                      ("sim", "rx"): {ATTITUDE_TARGET_ID: target},
                      ("gcs", "tx"): {STATUSTEXT_ID: text},
                      ("cmd", "tx"): {STATUSTEXT_ID: text}}

    def row(self, template, values: tuple, ns: int) -> None:
        """A controller row (``JsonRow`` layout, flat values): the FDI's decision, if it has
        one (the indices of ``fdi_motor`` and ``fdi_mode`` found once per layout)."""
        if template is not self._row_template:
            self._row_template, self._row_at = template, None
            at, i = {}, 0
            for key, n in template.layout:
                at[key] = i
                i += 1 if n is None else n
            if "fdi_motor" in at and "fdi_mode" in at:
                self._row_at = (at["fdi_motor"], at["fdi_mode"])
        if self._row_at is not None:
            a, b = self._row_at
            if (values[a], values[b]) != self.view.fdi:
                self.view.set_fdi(values[a], values[b], ns)

    _row_template = None
    _row_at = None

    def faults(self, obj: dict, ns: int) -> None:
        loss = obj.get("loss") if isinstance(obj, dict) else None
        if isinstance(loss, list):
            self.view.set_loss(loss, ns)


def motors_from_vehicle_toml(text: str) -> list[tuple[float, float]]:
    """Rotor positions (x_m, y_m) by id from a vehicle file's ``[[motor]]`` tables."""
    import tomllib
    d = tomllib.loads(text)
    ms = sorted(d.get("motor", []), key=lambda m: m.get("id", 0))
    return [(float(m["x_m"]), float(m["y_m"])) for m in ms]


def motors_of(vehicle) -> list[tuple[float, float]]:
    """Rotor positions (x_m, y_m) of a loaded ``core.vehicle.Vehicle``, motors 1..4."""
    return [(m.x_m, m.y_m) for m in vehicle.motors]
