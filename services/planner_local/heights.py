"""Heights of the movers a 3-D LiDAR tracks, above and below the flight band and in it (docs/algorithm.md §3.1).

The approach perception tracks them in the horizontal plane, as the band's movers are. Each cloud then gives
each moving track its vertical extent: the height of its points within the track's footprint. The edge that
faces the band sets the track's gap to the band, less the channels' spacing at the track's range (the true edge
may lie up to that far beyond the nearest channel that hit it), and the gap's rate of change (least squares over the last
second) how fast it closes. A track is a threat unless it is surely clear of the band over the dynamic
horizon: enough samples, and a gap that stays above a margin at the rate it closes. An unknown is a threat.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np

from shared.types import Track

FOOTPRINT_M = 0.3  # a track's points: within its radius + this, horizontally
WINDOW_S = 1.0  # the closing rate from the gaps of this last second
MIN_SAMPLES, MIN_SPAN_S = 4, 0.3  # fewer, or over less time: the rate is unknown (a threat)
CLEAR_MARGIN_M = 0.3  # the gap that must stay over the horizon for a track not to be a threat


class TrackHeights:
    """The vertical extent, vertical velocity and band gap of each moving approach track, from the clouds."""

    def __init__(self, band_m: float, spacing_rad: float = 0.0):
        """`spacing_rad`: the largest angle between the sensor's adjacent channels."""
        self.band_m, self.spacing = band_m, float(np.tan(spacing_rad))
        # per track id: (stamp, z_lo, z_hi, gap): world heights (the sensor's height added), the gap to the band
        # (< 0: in it)
        self._by_id: dict[str, deque] = {}

    def reset(self) -> None:
        self._by_id.clear()

    def observe(self, stamp: float, tracks, xy_world: np.ndarray, z_rel: np.ndarray, sensor_xy=(0.0, 0.0),
                sensor_z: float = 0.0) -> None:
        """One cloud's points (horizontal world positions, heights relative to the sensor at sensor_xy, sensor_z)
        for its moving tracks; tracks no longer there are forgotten. [decision] The heights are kept in the
        world frame, so that a track's vertical velocity is its own, not relative to a vehicle that climbs; its
        gap to the band is the sensor's."""
        seen = set()
        for tr in tracks:
            near = np.hypot(*(xy_world - np.asarray(tr.position, float)[:2]).T) <= tr.radius_m + FOOTPRINT_M
            if not near.any():
                continue
            z = z_rel[near]
            lo, hi = float(z.min()), float(z.max())
            if lo > 0:
                gap = lo - self.band_m  # above: its underside's height over the band
            elif hi < 0:
                gap = -self.band_m - hi  # below: the band's underside over its top
            else:
                gap = -self.band_m  # points above and below: it spans the band
            pad = self.spacing * float(np.hypot(*(np.asarray(tr.position, float)[:2] - sensor_xy)))
            gap -= pad
            # its extent widened by the same spacing: the true edges may lie that far beyond the points
            self._by_id.setdefault(tr.id, deque(maxlen=32)).append((stamp, sensor_z + lo - pad, sensor_z + hi + pad, gap))
            seen.add(tr.id)
        for gone in set(self._by_id) - seen:
            del self._by_id[gone]

    def rates(self, track_id: str):
        """(z_lo, z_hi, vz, gap, closing) of a track's newest sample (world heights) and last WINDOW_S, or None;
        vz and closing are None while too few samples say them."""
        samples = self._by_id.get(track_id)
        if samples is None:
            return None
        stamp, lo, hi, gap = samples[-1]
        recent = np.array([s for s in samples if s[0] >= stamp - WINDOW_S])
        if len(recent) < MIN_SAMPLES or recent[-1, 0] - recent[0, 0] < MIN_SPAN_S:
            return lo, hi, None, gap, None
        t = recent[:, 0] - recent[:, 0].mean()
        slope = lambda v: float(t @ (v - v.mean()) / (t @ t))  # noqa: E731
        vz = slope(0.5 * (recent[:, 1] + recent[:, 2]))
        return lo, hi, vz, gap, -slope(recent[:, 3])

    def annotate(self, tr: Track) -> Track:
        """The track with its vertical extent (world heights, widened by the channels' spacing at its range) and
        vertical velocity, where known."""
        r = self.rates(tr.id)
        if r is None:
            return tr
        lo, hi, vz, _, _ = r
        return dataclasses.replace(tr, z_range_m=(lo, hi), vz_mps=vz)

    def clear_of_band(self, track_id: str, horizon_s: float) -> bool:
        """Surely out of the band over the horizon: its gap, closing at the measured rate (never taken as
        opening), stays above CLEAR_MARGIN_M. Unknown: False."""
        r = self.rates(track_id)
        if r is None or r[4] is None:
            return False
        _, _, _, gap, closing = r
        return gap - max(closing, 0.0) * horizon_s > CLEAR_MARGIN_M
