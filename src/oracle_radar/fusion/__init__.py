"""The fusion center: slotted track-to-track fusion with information decorrelation."""

from oracle_radar.fusion.center import FusionCenter, FusionConfig, SlotOutput
from oracle_radar.fusion.offline import fuse_messages, slots_to_table

__all__ = ["FusionCenter", "FusionConfig", "SlotOutput", "fuse_messages", "slots_to_table"]
