"""Zones live: each zone's count, presence with a hold time, entries, exits and dwell, on
MQTT for any client, and in Home Assistant through its MQTT discovery.

Topics (``SITE`` the site file's name):

- ``oracle/SITE/zones/ZONE`` (retained): ``{"t", "count", "present", "entries", "exits",
  "dwell_s"}``, published when the count or the presence changes;
- ``oracle/SITE/status`` (retained): ``online`` while the service runs, ``offline`` after
  (the broker publishes it as the service's last will when the service dies);
- ``homeassistant/binary_sensor/oracle_SITE/ZONE_presence/config`` and
  ``homeassistant/sensor/oracle_SITE/ZONE_count/config`` (retained): Home Assistant's
  discovery of an occupancy binary sensor and a count sensor per zone, grouped in one
  device per site, their availability following the status topic.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from oracle_radar.fusion.region import inside

#: Home Assistant's default discovery prefix.
DISCOVERY_PREFIX = "homeassistant"


@dataclass
class ZoneState:
    count: int = 0
    present: bool = False
    entries: int = 0  # tracks that came into the zone, since the start
    exits: int = 0  # tracks that left it (or ended in it)
    since: float | None = None  # when the zone became occupied (present)
    empty_since: float | None = None  # when its count last fell to 0
    ids: set[int] = field(default_factory=set)


class ZoneWatch:
    """Per zone of ``site``: the count of the fused tracks inside each slot, presence that
    turns on with the first track and off only after ``hold_s`` without any (a track that
    drops for a slot does not make it flicker), entries and exits by track id, and the
    dwell (seconds occupied so far)."""

    def __init__(self, site, hold_s: float = 2.0) -> None:
        if not hold_s >= 0:
            raise ValueError("hold_s must be >= 0")
        self.site, self.hold_s = site, hold_s
        self.state = {z: ZoneState() for z in site.zones}

    def update(self, t: float, ids, xy) -> list[str]:
        """One slot's reported tracks (ids, positions on the floor plan); the zones whose
        count or presence changed."""
        ids = np.asarray(ids, dtype=np.int64)
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        changed = []
        for zone, poly in self.site.zones.items():
            st = self.state[zone]
            now = set(ids[inside(xy, poly)].tolist()) if len(ids) else set()
            st.entries += len(now - st.ids)
            st.exits += len(st.ids - now)
            st.ids = now
            was = (st.count, st.present)
            st.count = len(now)
            if st.count:
                st.empty_since = None
                if not st.present:
                    st.present, st.since = True, t
            elif st.present:
                if st.empty_since is None:
                    st.empty_since = t
                if t - st.empty_since >= self.hold_s:
                    st.present, st.since = False, None
            if (st.count, st.present) != was:
                changed.append(zone)
        return changed

    def as_dict(self) -> dict[str, dict]:
        """``{zone: {"count", "present"}}`` now (the live view's ``/zones``)."""
        return {z: {"count": st.count, "present": st.present} for z, st in self.state.items()}

    def payload(self, zone: str, t: float) -> bytes:
        st = self.state[zone]
        dwell = 0.0 if st.since is None else round(t - st.since, 3)
        return json.dumps(
            {"t": t, "count": st.count, "present": st.present, "entries": st.entries,
             "exits": st.exits, "dwell_s": dwell},
            separators=(",", ":"),
        ).encode()  # fmt: skip


def site_json(site) -> dict:
    """The floor plan for the live view's ``/site``: ``{"floor": [...], "zones": {...}}``."""
    return {
        "name": site.name,
        "floor": [p.tolist() for p in site.floor],
        "zones": {z: p.tolist() for z, p in site.zones.items()},
    }


def zone_topic(site: str, zone: str) -> str:
    return f"oracle/{site}/zones/{zone}"


def status_topic(site: str) -> str:
    return f"oracle/{site}/status"


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_").lower() or "x"


def discovery_messages(site, prefix: str = DISCOVERY_PREFIX) -> list[tuple[str, bytes]]:
    """Home Assistant's MQTT discovery for ``site``: per zone an occupancy ``binary_sensor``
    and a count ``sensor`` (topic, retained payload), one device for the site."""
    node = f"oracle_{_slug(site.name)}"
    device = {
        "identifiers": [node],
        "name": f"oracle-radar {site.name}",
        "manufacturer": "oracle-radar",
        "model": "mmWave radar network",
    }
    avail = {
        "availability_topic": status_topic(site.name),
        "payload_available": "online",
        "payload_not_available": "offline",
    }
    out = []
    for zone in site.zones:
        z = _slug(zone)
        state = zone_topic(site.name, zone)
        presence = {
            "name": f"{zone} occupancy",
            "unique_id": f"{node}_{z}_presence",
            "object_id": f"{node}_{z}_presence",
            "state_topic": state,
            "value_template": "{{ 'ON' if value_json.present else 'OFF' }}",
            "payload_on": "ON",
            "payload_off": "OFF",
            "device_class": "occupancy",
            "device": device,
            **avail,
        }
        count = {
            "name": f"{zone} people",
            "unique_id": f"{node}_{z}_count",
            "object_id": f"{node}_{z}_count",
            "state_topic": state,
            "value_template": "{{ value_json.count }}",
            "unit_of_measurement": "people",
            "state_class": "measurement",
            "icon": "mdi:account-group",
            "device": device,
            **avail,
        }
        out.append(
            (f"{prefix}/binary_sensor/{node}/{z}_presence/config", json.dumps(presence).encode())
        )
        out.append((f"{prefix}/sensor/{node}/{z}_count/config", json.dumps(count).encode()))
    return out
