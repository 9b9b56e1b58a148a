"""Offline fusion of a recording through the live fusion center (:func:`fuse_messages`),
and what the CLI prints of it: the fused-track table and the radars' latest arrivals."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from oracle_radar.fusion.center import FusionCenter
from oracle_radar.fusion.config import FusionConfig
from oracle_radar.fusion.slot import SlotOutput
from oracle_radar.io.poses import PoseChange, PoseSet
from oracle_radar.io.recording import RadarMessage, median_frame_period
from oracle_radar.models.pose import Pose2D


def fuse_messages(
    messages: Iterable[RadarMessage],
    poses: PoseSet | Mapping[str, Pose2D],
    config: FusionConfig | None = None,
    *,
    t0: float | None = None,
    until: float | None = None,
    since_rx: float | None = None,
    pose_changes: Iterable[PoseChange] = (),
    center_type: type[FusionCenter] = FusionCenter,
) -> tuple[list[SlotOutput], FusionCenter]:
    """Offline fusion of a recording, exactly as the live center would see it.

    With arrival times (``rx``) the messages are pushed in arrival order and the center's
    clock is ``rx``: before each message every slot whose deadline has passed is processed,
    so a message arriving after its slot closed is late, as it would be live. Without
    ``rx`` the messages are taken in timestamp order with no latency. ``t0`` (tau_0, the
    slot grid's origin) defaults to one slot before the earliest timestamp; ``until``
    (a fusion-center clock) processes the slots due by then after the last message, as a
    live center does until it stops. A live service's tau_0 and last clock reproduce its
    output exactly from its recording. ``since_rx`` leaves out the messages that arrived
    before it (those a self-calibrating service let go while it waited). ``pose_changes``:
    radars' poses changed from a slot on, as a live service that adopted them logged them
    (:meth:`FusionCenter.set_pose`). ``center_type``: a subclass of :class:`FusionCenter`
    to run (one that records more of each slot, for a study).
    """
    msgs = [
        m
        for m in messages
        if m.has_tracks and (since_rx is None or (m.rx is not None and m.rx >= since_rx))
    ]
    cfg = config or FusionConfig()
    if cfg.slot_s is None:
        cfg = FusionConfig(**{**cfg.__dict__, "slot_s": median_frame_period(msgs)})
    live = bool(msgs) and all(m.rx is not None for m in msgs)
    order = sorted(msgs, key=(lambda m: m.rx) if live else (lambda m: m.t))
    # tau_0: one slot before the earliest timestamp, whatever order the messages come in
    if t0 is None and msgs:
        t0 = min(m.t for m in msgs) - cfg.slot_s
    center = center_type(poses, cfg, t0=t0)
    for change in pose_changes:
        center.set_pose(change.radar, change.pose, change.slot)
    out: list[SlotOutput] = []
    for msg in order:
        if live:
            out += center.step(msg.rx)
        center.push(msg)
    if until is not None:
        out += center.step(until)
    out += center.flush()
    return out, center


def slots_to_table(slots: list[SlotOutput]):
    """Fused-track table (``t,track_id,x,y,vx,vy``) of slot outputs."""
    from oracle_radar.io.tables import TrackTable

    rows = [s for s in slots if len(s.ids)]
    if not rows:
        return TrackTable.empty(with_velocity=True)
    return TrackTable(
        np.concatenate([np.full(len(s.ids), s.t) for s in rows]),
        np.concatenate([s.ids for s in rows]),
        np.vstack([s.states[:, :2] for s in rows]),
        np.vstack([s.states[:, 2:4] for s in rows]),
    )


def lateness_line(waits: dict[str, float], max_latency_s: float) -> str | None:
    """The per-radar longest wait of a track set after its slot's end, against the
    budget (what --max-latency has to cover); None without arrival times."""
    if not waits:
        return None
    each = ", ".join(f"{r} {w:.3f} s" for r, w in sorted(waits.items()))
    return (
        f"latest arrival of a track set after its slot's end: {each} "
        f"(a slot is fused {max_latency_s:g} s after its end: --max-latency)"
    )
