"""A flight rebuilt from its MCAP file alone: :func:`load_flight`, and :func:`write_flight`.

``load_flight(path) -> (FlightLog, Scenario | None, meta)`` reads the topics, metadata and
attachments named in :mod:`.topics`:

* one :class:`~quadftc_sitl.core.sim.FlightLog` row per controller step
  (``/controller/internals``): step ``k = round(t_s / dt)``, ``t = k * dt`` (what
  ``core.sim.simulate`` stores), attitude, reference, error, motors and the law's internals
  (``torque`` and ``thrust`` go to ``extra``).  A step logged twice keeps its first row;
* ``losses``: the ``/vehicle/faults`` changes forward-filled: a change applies to the steps
  from its ``step`` on (or, without ``step``, to the steps with ``t >= t_s``, 1e-9 s
  tolerance, the comparison ``simulate`` makes); healthy before the first change;
* the scenario, parsed from the attached scenario TOML with its ``vehicle`` path pointed at
  the attached ``vehicle.toml`` (in a temporary folder; :func:`scenario.load_scenario` does
  the validation); ``None`` if the file has no such attachments or they do not parse (the
  reason is in ``meta["scenario_error"]``);
* ``fault_times``: ``scenario.faults.onsets()`` when the scenario parsed, else the times at
  which the recorded losses changed;
* ``meta``: ``path``, ``law``, ``preset``, ``scenario`` (name), ``dt_s``, ``run`` (the
  ``quadftc.run`` metadata), ``metadata`` (every metadata record, name -> dict),
  ``attachments`` (name -> media type), ``scenario_error``.

Errors about the file (missing, not MCAP, truncated: run ``quadftc log recover``, no
messages, no flight in it) raise :class:`.logtools.LogError` with a message naming the file.

``write_flight(path, log, scenario, ...)`` writes a FlightLog in the same layout (tests, and
in-process flights one wants to keep).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from .logtools import LogError, check
from .topics import (
    FAULTS_TOPIC,
    INTERNALS_FIXED,
    INTERNALS_TOPIC,
    RUN_METADATA,
    TOML_MEDIA_TYPE,
    VEHICLE_ATTACHMENT,
)

__all__ = ["load_flight", "scenario_from_attachments", "write_flight"]

_TOL_S = 1e-9


# ------------------------------------------------------------------ scenario


_VEHICLE_KEY = re.compile(r"""^(\s*vehicle\s*=\s*)("(?:[^"\\]|\\.)*"|'[^']*')(.*)$""")
_TABLE = re.compile(r"^\s*\[")


def _point_vehicle_at(text: str, vehicle_file: str) -> str:
    """The scenario text with its top-level ``vehicle = "..."`` replaced by ``vehicle_file``
    (added if the scenario relies on the default)."""
    lines = text.splitlines(keepends=True)
    for i, line in enumerate(lines):
        if _TABLE.match(line):
            break  # top-level keys come before the first table
        m = _VEHICLE_KEY.match(line.rstrip("\r\n"))
        if m:
            lines[i] = f"{m.group(1)}{json.dumps(vehicle_file)}{m.group(3)}\n"
            return "".join(lines)
    return f"vehicle = {json.dumps(vehicle_file)}\n" + text


def scenario_from_attachments(attachments: dict[str, bytes], scenario_name: str | None = None,
                              original_path: str | None = None):
    """Parse the attached scenario (+ ``vehicle.toml``) into a Scenario.

    ``attachments``: name -> data.  The scenario attachment is the TOML whose name is the
    basename of ``original_path`` if given, else the only TOML other than the vehicle.
    Raises ValueError (ConfigError included) saying why it cannot.
    """
    from ..scenario import load_scenario

    if VEHICLE_ATTACHMENT not in attachments:
        raise ValueError(f"no {VEHICLE_ATTACHMENT} attachment")
    names = [n for n in attachments if n != VEHICLE_ATTACHMENT and n.endswith(".toml")]
    if original_path and os.path.basename(original_path) in attachments:
        name = os.path.basename(original_path)
    elif len(names) == 1:
        name = names[0]
    elif scenario_name and f"{scenario_name}.toml" in attachments:
        name = f"{scenario_name}.toml"
    else:
        raise ValueError(f"no scenario attachment (TOML attachments: {sorted(names) or 'none'})")
    try:
        text = attachments[name].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"scenario attachment {name} is not UTF-8: {exc}") from None
    with tempfile.TemporaryDirectory(prefix="quadftc-scenario-") as d:
        (Path(d) / VEHICLE_ATTACHMENT).write_bytes(attachments[VEHICLE_ATTACHMENT])
        sc_path = Path(d) / (name if name != VEHICLE_ATTACHMENT else "scenario.toml")
        sc_path.write_text(_point_vehicle_at(text, VEHICLE_ATTACHMENT), encoding="utf-8")
        sc = load_scenario(sc_path)
    # as if read from where it was flown from: its own path and text
    return dataclasses.replace(sc, path=original_path or name, source=text)


# ------------------------------------------------------------------ reading


def _read(path: str) -> tuple[list[dict], list[dict], dict[str, dict], dict[str, tuple[str, bytes]]]:
    rows: list[dict] = []
    faults: list[dict] = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()} if summary is not None else set()
        want = [t for t in (INTERNALS_TOPIC, FAULTS_TOPIC) if t in topics]
        if want:
            for _, ch, msg in reader.iter_messages(topics=want, log_time_order=False):
                try:
                    doc = json.loads(msg.data)
                except ValueError:
                    raise LogError(f"{path}: {ch.topic} holds a message that is not JSON") from None
                (rows if ch.topic == INTERNALS_TOPIC else faults).append(doc)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: (a.media_type, bytes(a.data)) for a in reader.iter_attachments()}
    return rows, faults, metadata, attachments


def _float(s: Any) -> float | None:
    try:
        v = float(s)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) and v > 0 else None


def load_flight(path: str | os.PathLike):
    """``(FlightLog, Scenario | None, meta)`` from a flight's MCAP (see the module docstring)."""
    from ..core.sim import FlightLog

    p = os.fspath(path)
    check(p)  # LogError for missing / not MCAP / truncated (suggests recover) / empty
    try:
        rows, faults, metadata, attachments = _read(p)
    except LogError:
        raise
    except Exception as exc:  # a damaged file that passed the footer check
        raise LogError(f"{p}: unreadable MCAP ({type(exc).__name__}: {exc})") from None
    if not rows:
        raise LogError(f"{p}: holds no flight (no {INTERNALS_TOPIC} messages; "
                       f"is it a 'quadftc run' flight log?)")
    run = metadata.get(RUN_METADATA, {})
    meta: dict[str, Any] = {
        "path": p,
        "run": run,
        "metadata": metadata,
        "attachments": {n: mt for n, (mt, _) in attachments.items()},
        "scenario_error": None,
    }
    scenario = None
    try:
        scenario = scenario_from_attachments({n: d for n, (_, d) in attachments.items()},
                                             run.get("scenario"), run.get("scenario_path"))
    except Exception as exc:  # ConfigError, ValueError, OSError...: report without it
        meta["scenario_error"] = str(exc)

    dt = scenario.dt_s if scenario is not None else _float(run.get("dt_s"))
    if dt is None:
        ts = np.array([r["t_s"] for r in rows[:1000]], dtype=float)
        d = np.diff(np.unique(ts))
        if not len(d):
            raise LogError(f"{p}: cannot tell the step length (no scenario, no dt_s, one step)")
        dt = float(np.median(d))
    law = run.get("law") or Path(p).stem
    name = scenario.name if scenario is not None else run.get("scenario", "")
    meta.update(law=law, preset=run.get("preset"), scenario=name, dt_s=dt)

    try:
        log = _flightlog(rows, faults, dt, law, name, FlightLog)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise LogError(f"{p}: {INTERNALS_TOPIC} / {FAULTS_TOPIC} messages not as expected "
                       f"({type(exc).__name__}: {exc})") from None
    if scenario is not None:
        log.fault_times = scenario.faults.onsets()
    log.extra["source"] = p
    return log, scenario, meta


def _flightlog(rows: list[dict], faults: list[dict], dt: float, law: str, name: str, FlightLog):
    by_step: dict[int, dict] = {}
    for r in rows:
        k = int(round(r["t_s"] / dt))
        by_step.setdefault(k, r)  # a repeat keeps the first row
    steps = sorted(by_step)
    ordered = [by_step[k] for k in steps]
    n = len(ordered)
    t = np.array([k * dt for k in steps])

    # fault changes, in time order; forward-filled onto the steps
    changes = []
    for f in faults:
        loss = tuple(float(x) for x in f["loss"])
        step = f.get("step")
        changes.append((float(f["t_s"]), None if step is None else int(step), loss))
    changes.sort(key=lambda c: c[0])
    n_motors = len(changes[0][2]) if changes else 4
    losses = np.zeros((n, n_motors))
    for t_s, step, loss in changes:
        first = np.searchsorted(np.array(steps), step, "left") if step is not None \
            else int(np.searchsorted(t, t_s - _TOL_S, "left"))
        losses[first:] = loss

    def col(key: str) -> np.ndarray:
        return np.array([tuple(r[key]) for r in ordered])

    keys = [k for k in ordered[0] if k not in INTERNALS_FIXED]
    internals = {k: np.array([tuple(r[k]) for r in ordered]) for k in keys}
    onsets, prev = [], (0.0,) * n_motors
    for t_s, _, loss in changes:
        if loss != prev and (not onsets or onsets[-1] != t_s):
            onsets.append(t_s)
        prev = loss
    log = FlightLog(law, name, t, col("attitude"), col("reference"), col("error"), col("motors"),
                    losses, internals, onsets)
    if "torque" in ordered[0]:
        log.extra["torque"] = col("torque")
    if "thrust" in ordered[0]:
        log.extra["thrust"] = np.array([r["thrust"] for r in ordered])
    log.extra["fault_changes"] = [(t_s, list(loss)) for t_s, _, loss in changes]
    return log


# ------------------------------------------------------------------ writing


def write_flight(path: str | os.PathLike, log, scenario=None, *, preset: str = "",
                 torque=None, thrust=None, run: dict | None = None, dt_s: float | None = None) -> None:
    """Write a FlightLog as a flight MCAP (:mod:`.topics` layout) with the FlightRecorder.

    Rows at ``log_time = round(t * 1e9)``; a ``/vehicle/faults`` message at step 0 and at
    each step where ``log.losses`` changes (with its ``step``); the scenario and vehicle
    TOML texts as attachments when ``scenario`` is given; ``run`` adds to the
    ``quadftc.run`` metadata.
    """
    from .recorder import FlightRecorder

    n = len(log.t)
    torque = np.zeros((n, 3)) if torque is None else np.asarray(torque)
    thrust = np.zeros(n) if thrust is None else np.asarray(thrust)
    dt = dt_s if dt_s is not None else (scenario.dt_s if scenario is not None else
                                        float(np.median(np.diff(log.t))) if n > 1 else 0.001)
    with FlightRecorder(path) as rec:
        meta = {"law": log.law, "scenario": log.scenario, "preset": preset, "dt_s": repr(dt),
                "steps": str(n), "mode": "written by recording.flightlog.write_flight"}
        if scenario is not None:
            meta["scenario_path"] = scenario.path
            rec.add_attachment(Path(scenario.path).name, scenario.source.encode(), TOML_MEDIA_TYPE)
            rec.add_attachment(VEHICLE_ATTACHMENT, scenario.vehicle.source.encode(), TOML_MEDIA_TYPE)
        meta.update({k: str(v) for k, v in (run or {}).items()})
        rec.add_metadata(RUN_METADATA, meta)
        prev = None
        for k in range(n):
            ns = int(round(float(log.t[k]) * 1e9))
            loss = [float(x) for x in log.losses[k]]
            if loss != prev:
                rec.json(FAULTS_TOPIC, {"t_s": float(log.t[k]), "step": k, "loss": loss}, ns)
                prev = loss
            row = {"t_s": float(log.t[k]), "attitude": log.attitude[k].tolist(),
                   "reference": log.reference[k].tolist(), "error": log.error[k].tolist(),
                   "torque": torque[k].tolist(), "thrust": float(thrust[k]),
                   "motors": log.motors[k].tolist()}
            for name, v in log.internals.items():
                row[name] = v[k].tolist()
            rec.json(INTERNALS_TOPIC, row, ns)
