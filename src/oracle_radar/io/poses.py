"""Poses files: ``{"reference": NAME, "radars": {NAME: {"x", "y", "theta_deg", ...}}}``."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from oracle_radar.io.errors import FormatError
from oracle_radar.models.pose import Pose2D


@dataclass(frozen=True)
class PoseSet:
    """Radar poses in one frame.

    Attributes
    ----------
    poses : radar name -> pose in the frame (insertion order is kept: the first radar is the
        default reference of ``oracle evaluate``).
    reference : the frame's name (a radar's name for a calibrated set), or None.
    info : per-radar optional fields (quality, residuals, ...), kept for round trips.
    meta : optional top-level fields.
    """

    poses: dict[str, Pose2D]
    reference: str | None = None
    info: dict[str, dict[str, Any]] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return list(self.poses)

    def relative_to(self, name: str) -> PoseSet:
        """The same poses expressed in the frame of radar ``name``."""
        if name not in self.poses:
            raise KeyError(f"radar {name!r} is not in the pose set ({', '.join(self.poses)})")
        inv = self.poses[name].inverse()
        return PoseSet(
            {k: inv.compose(p) for k, p in self.poses.items()},
            reference=name,
            info=self.info,
            meta=self.meta,
        )


def read_poses(path: str | Path) -> PoseSet:
    """Read and validate a poses file."""
    path = Path(path)
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise FormatError(f"cannot open: {exc.strerror or exc}", source=src) from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FormatError(f"invalid JSON ({exc.msg})", source=src, line=exc.lineno) from None
    return poses_from_dict(obj, source=src)


def poses_from_dict(obj: Any, *, source: str = "<poses>") -> PoseSet:
    if not isinstance(obj, dict):
        raise FormatError("a poses file must be a JSON object", source=source)
    radars = obj.get("radars")
    if not isinstance(radars, dict) or not radars:
        raise FormatError(
            "required, a non-empty object of radar poses", source=source, field="radars"
        )
    ref = obj.get("reference")
    if ref is not None and not isinstance(ref, str):
        raise FormatError("expected a string", source=source, field="reference")
    poses: dict[str, Pose2D] = {}
    info: dict[str, dict[str, Any]] = {}
    for name, p in radars.items():
        if not isinstance(p, dict):
            raise FormatError("expected an object", source=source, field=f"radars.{name}")
        poses[name] = Pose2D.from_deg(*_pose_values(p, source, f"radars.{name}."))
        extra = {k: v for k, v in p.items() if k not in ("x", "y", "theta_deg")}
        if extra:
            info[name] = extra
    meta = {k: v for k, v in obj.items() if k not in ("reference", "radars")}
    return PoseSet(poses, reference=ref, info=info, meta=meta)


def _pose_values(obj: dict, source: str, prefix: str = "", line: int | None = None) -> list:
    """``x``, ``y``, ``theta_deg`` of a pose object, each required to be a finite number
    (a FormatError names the field, ``prefix`` first)."""
    vals = []
    for k in ("x", "y", "theta_deg"):
        v = obj.get(k)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise FormatError(
                "required, a finite number", source=source, line=line, field=prefix + k
            )
        vals.append(float(v))
    return vals


def poses_to_dict(ps: PoseSet, decimals: int = 6) -> dict[str, Any]:
    radars: dict[str, Any] = {}
    for name, p in ps.poses.items():
        d: dict[str, Any] = {
            "x": round(p.x_m, decimals),
            "y": round(p.y_m, decimals),
            "theta_deg": round(p.theta_deg, decimals),
        }
        d.update(ps.info.get(name, {}))
        radars[name] = d
    out: dict[str, Any] = {}
    if ps.reference is not None:
        out["reference"] = ps.reference
    out["radars"] = radars
    out.update(ps.meta)
    return out


def write_poses(path: str | Path, ps: PoseSet) -> None:
    Path(path).write_text(json.dumps(poses_to_dict(ps), indent=2) + "\n", encoding="utf-8")


@dataclass(frozen=True)
class PoseChange:
    """A radar's pose changed while running: ``pose`` (the fusion's central frame) used
    from slot ``slot`` on (:meth:`oracle_radar.fusion.FusionCenter.set_pose`)."""

    slot: int
    radar: str
    pose: Pose2D

    def to_dict(self) -> dict[str, Any]:
        """One line of a pose-changes file; the numbers in full (``repr``) precision, so
        that :func:`read_pose_changes` gives back the same pose to the last bit."""
        p = self.pose
        return {"slot": self.slot, "radar": self.radar, "x": p.x_m, "y": p.y_m,
                "theta_deg": p.theta_deg}  # fmt: skip

    @classmethod
    def from_values(cls, slot: int, radar: str, x: float, y: float, theta_deg: float):
        return cls(int(slot), radar, Pose2D.from_deg(float(x), float(y), float(theta_deg)))


def read_pose_changes(path: str | Path) -> list[PoseChange]:
    """Read a pose-changes file (JSON Lines of ``{"slot", "radar", "x", "y",
    "theta_deg"}``, as ``oracle serve --adopt-poses`` writes it), in slot order."""
    path = Path(path)
    src = str(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise FormatError(f"cannot open: {exc.strerror or exc}", source=src) from None
    out = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise FormatError(f"invalid JSON ({exc.msg})", source=src, line=n) from None
        if not isinstance(obj, dict):
            raise FormatError("expected a JSON object", source=src, line=n)
        slot, radar = obj.get("slot"), obj.get("radar")
        if isinstance(slot, bool) or not isinstance(slot, int) or slot < 0:
            raise FormatError("required, a slot index >= 0", source=src, line=n, field="slot")
        if not isinstance(radar, str) or not radar:
            raise FormatError("required, a radar name", source=src, line=n, field="radar")
        out.append(PoseChange.from_values(slot, radar, *_pose_values(obj, src, line=n)))
    return sorted(out, key=lambda c: c.slot)
