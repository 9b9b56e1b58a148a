"""Site files (formats.md, "Site file"): the floor plan, named zones, and the anchor that puts
a self-calibrated network on the plan.

``{"name": "lab", "anchor": {"radar": "r1", "x": 0.05, "y": 2.0, "theta_deg": -87.0},
"floor": [[0, 0], [7, 0], [7, 4], [0, 4]], "zones": {"desk": [[0, 0], [2, 0], ...]}}``

A building's site also lists its **areas** (optional): ``"areas": {"west": {"radars": ["r1",
"r2", "r3"], "floor": [[0, 0], [10, 0], [10, 8], [0, 8]]}, ...}``, each fused by its own
fusion process (``oracle serve --area west``) from its radars; a radar may belong to two
areas where they meet, and the building map (:mod:`oracle_radar.fusion.building`) keeps one
identity per person across them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oracle_radar.fusion.region import as_polygon, inside
from oracle_radar.io.errors import FormatError
from oracle_radar.io.poses import PoseSet
from oracle_radar.models.pose import Pose2D


@dataclass(frozen=True)
class Area:
    """One area of a building: its ``radars`` (fused together by one process) and the part
    of the floor plan it covers (``floor``: a polygon, or None: wherever its radars see)."""

    name: str
    radars: tuple[str, ...]
    floor: np.ndarray | None = None


@dataclass(frozen=True)
class Site:
    """A site: ``name``; ``anchor`` ``(radar, pose of that radar on the floor plan)`` or
    None (poses already in floor coordinates); ``floor``: the walkable area as polygons
    (rooms; empty: anywhere); ``zones``: name -> polygon (they may overlap); ``areas``:
    name -> :class:`Area` (empty: one area of every radar)."""

    name: str
    anchor: tuple[str, Pose2D] | None = None
    floor: tuple[np.ndarray, ...] = ()
    zones: dict[str, np.ndarray] = field(default_factory=dict)
    areas: dict[str, Area] = field(default_factory=dict)

    def area(self, name: str) -> Area:
        """The area ``name``; KeyError naming the site's areas otherwise."""
        if name not in self.areas:
            have = ", ".join(self.areas) or "none"
            raise KeyError(f"site {self.name!r} has no area {name!r} (its areas: {have})")
        return self.areas[name]

    def floor_poses(self, poses: PoseSet) -> PoseSet:
        """``poses`` carried onto the floor plan: through the anchor (the anchor radar's
        pose in ``poses`` goes to its place on the plan, every other radar with it), or as
        they are without one."""
        if self.anchor is None:
            return poses
        radar, on_floor = self.anchor
        if radar not in poses.poses:
            raise KeyError(
                f"the site's anchor radar {radar!r} is not in the poses ({', '.join(poses.names)})"
            )
        to_floor = on_floor.compose(poses.poses[radar].inverse())
        return PoseSet(
            {k: to_floor.compose(p) for k, p in poses.poses.items()},
            reference=f"floor of {self.name}",
            info=poses.info,
            meta=poses.meta,
        )

    def counts(self, xy: np.ndarray) -> dict[str, int]:
        """How many of the points ``xy`` (n, 2) lie in each zone."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return {z: int(inside(xy, poly).sum()) if len(xy) else 0 for z, poly in self.zones.items()}


def _polygon(value, fld: str, src: str) -> np.ndarray:
    try:
        return as_polygon(value)
    except ValueError as exc:
        raise FormatError(str(exc).replace("boundary: ", ""), source=src, field=fld) from None


def _number(obj: dict, key: str, fld: str, src: str) -> float:
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise FormatError("required, a finite number", source=src, field=f"{fld}.{key}")
    return float(v)


def parse_site(obj, source: str = "<site>") -> Site:
    """A site from its JSON object; :class:`FormatError` naming the field otherwise."""
    if not isinstance(obj, dict):
        raise FormatError("expected a JSON object", source=source)
    name = obj.get("name", "site")
    if not isinstance(name, str) or not name or any(c in name for c in "/#+"):
        raise FormatError("a non-empty name without / # +", source=source, field="name")
    anchor = None
    if obj.get("anchor") is not None:
        a = obj["anchor"]
        if not isinstance(a, dict) or not isinstance(a.get("radar"), str):
            raise FormatError("expected {radar, x, y, theta_deg}", source=source, field="anchor")
        pose = Pose2D.from_deg(
            _number(a, "x", "anchor", source),
            _number(a, "y", "anchor", source),
            _number(a, "theta_deg", "anchor", source),
        )
        anchor = (a["radar"], pose)
    floor: tuple[np.ndarray, ...] = ()
    if obj.get("floor") is not None:
        f = obj["floor"]
        if not isinstance(f, list) or not f:
            raise FormatError("a polygon or a list of polygons", source=source, field="floor")
        many = isinstance(f[0], list) and f[0] and isinstance(f[0][0], list)
        rooms = f if many else [f]
        floor = tuple(
            _polygon(r, f"floor[{i}]" if many else "floor", source) for i, r in enumerate(rooms)
        )
    zones: dict[str, np.ndarray] = {}
    z = obj.get("zones", {})
    if not isinstance(z, dict):
        raise FormatError("expected {name: polygon}", source=source, field="zones")
    for zname, poly in z.items():
        if not zname or any(c in zname for c in "/#+"):
            raise FormatError("a zone name without / # +", source=source, field=f"zones.{zname}")
        zones[zname] = _polygon(poly, f"zones.{zname}", source)
    return Site(name, anchor, floor, zones, _areas(obj.get("areas", {}), source))


def _areas(obj, source: str) -> dict[str, Area]:
    if not isinstance(obj, dict):
        raise FormatError("expected {name: {radars, floor}}", source=source, field="areas")
    out: dict[str, Area] = {}
    for aname, a in obj.items():
        fld = f"areas.{aname}"
        if not aname or any(c in aname for c in "/#+"):
            raise FormatError("an area name without / # +", source=source, field=fld)
        if not isinstance(a, dict):
            raise FormatError("expected {radars, floor}", source=source, field=fld)
        radars = a.get("radars")
        if (
            not isinstance(radars, list)
            or not radars
            or not all(isinstance(r, str) and r for r in radars)
            or len(set(radars)) < len(radars)
        ):
            raise FormatError(
                "required, a list of distinct radar names", source=source, field=f"{fld}.radars"
            )
        poly = None if a.get("floor") is None else _polygon(a["floor"], f"{fld}.floor", source)
        out[aname] = Area(aname, tuple(radars), poly)
    return out


def read_site(path: str | Path) -> Site:
    path = Path(path)
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise FormatError(f"cannot open: {exc.strerror or exc}", source=str(path)) from None
    except json.JSONDecodeError as exc:
        raise FormatError(f"invalid JSON ({exc.msg})", source=str(path), line=exc.lineno) from None
    return parse_site(obj, str(path))
