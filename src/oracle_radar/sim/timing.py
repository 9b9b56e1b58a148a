"""Clocks and network of a radar deployment.

- Each radar starts its frames at a random phase and produces one every ``1 / frame_rate``
  seconds, with a small jitter (``frame_jitter_s``).
- Its clock is NTP-disciplined: ``t_radar = t_true * (1 + drift) + offset``, with an offset
  of a few to tens of milliseconds (``clock_offset_std_s``) and a drift of tens of ppm.
- A frame reaches the fusion center ``processing + latency`` seconds after it was sensed
  (fusion-center clock = true time); ``loss_probability`` of frames never arrive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TimingModel:
    frame_jitter_s: float = 0.002
    clock_offset_std_s: float = 0.015
    clock_drift_std_ppm: float = 20.0
    processing_s: float = 0.010
    latency_median_s: float = 0.005
    latency_sigma: float = 0.6
    loss_probability: float = 0.01


@dataclass(frozen=True)
class RadarClock:
    """One radar's clock: ``t_radar = t_true * (1 + drift) + offset``."""

    offset_s: float
    drift: float

    def read(self, t_true_s: np.ndarray) -> np.ndarray:
        return np.asarray(t_true_s) * (1.0 + self.drift) + self.offset_s


def draw_clock(model: TimingModel, rng: np.random.Generator) -> RadarClock:
    return RadarClock(
        float(rng.normal(0, model.clock_offset_std_s)),
        float(rng.normal(0, model.clock_drift_std_ppm) * 1e-6),
    )


def frame_times(
    duration_s: float, frame_rate_hz: float, model: TimingModel, rng: np.random.Generator
) -> np.ndarray:
    """True sensing times of one radar's frames in ``[0, duration_s)``."""
    T = 1.0 / frame_rate_hz
    t = rng.uniform(0, T) + np.arange(0.0, duration_s, T)
    t = t + rng.normal(0, model.frame_jitter_s, len(t))
    t = np.sort(t[(t >= 0) & (t < duration_s)])
    return t


def arrival_delays(n: int, model: TimingModel, rng: np.random.Generator) -> np.ndarray:
    """Sensing-to-arrival delays; ``nan`` for frames lost on the network."""
    d = model.processing_s + model.latency_median_s * rng.lognormal(0.0, model.latency_sigma, n)
    d[rng.random(n) < model.loss_probability] = np.nan
    return d
