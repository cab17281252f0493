"""The in-memory motion capture: named 3-D point tracks in SI units, z up.

Every reader (C3D, BVH, ASF/AMC, MoCap Toolbox .mat) and the synthetic dancer return a
:class:`Capture`. Conventions (ARCHITECTURE.md): metres, seconds, world z up, floor z = 0
(readers do not move the floor; recognition estimates it), NaN where a marker is missing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import CaptureError


@dataclass
class Capture:
    """Marker or joint-position tracks of one performance.

    Attributes:
        times: (N,) sample times [s], uniform at ``rate_hz``, starting at 0.
        points: name -> (N, 3) positions [m] in the world frame (z up); NaN = missing.
        rate_hz: sampling rate [Hz].
        source: file the capture came from (or ``"synthetic seed=N"``).
        kind: ``"markers"`` (optical markers) or ``"skeleton"`` (joint centres from FK).
        rotations: skeleton input only: joint name -> (N, 3, 3) world rotation matrices.
        notes: what the reader assumed or converted (units, up axis, rate, gaps filled),
            one human-readable line each; the CLI prints them.
    """

    times: np.ndarray
    points: dict[str, np.ndarray]
    rate_hz: float
    source: str
    kind: str = "markers"
    rotations: dict[str, np.ndarray] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, dtype=float)
        n = self.times.shape[0]
        if self.rate_hz is None or not np.isfinite(self.rate_hz) or self.rate_hz <= 0:
            raise CaptureError(self.source, "rate", f"expected a positive frame rate, got {self.rate_hz}")
        if not self.points:
            raise CaptureError(self.source, "points", "expected at least one marker or joint track, found none")
        for name, p in list(self.points.items()):
            p = np.asarray(p, dtype=float)
            if p.shape != (n, 3):
                raise CaptureError(self.source, name, f"expected a ({n}, 3) track, got shape {p.shape}")
            self.points[name] = p

    @property
    def n_frames(self) -> int:
        """Number of samples."""
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        """Duration [s] from the first to the last sample."""
        return float(self.times[-1] - self.times[0]) if self.n_frames else 0.0

    @property
    def names(self) -> list[str]:
        """Track names in file order."""
        return list(self.points)

    def point(self, name: str) -> np.ndarray:
        """(N, 3) track of ``name``; a :class:`CaptureError` lists the names present."""
        try:
            return self.points[name]
        except KeyError:
            raise CaptureError(
                self.source, name, f"no such marker; the capture has: {', '.join(self.names)}"
            ) from None

    def window(self, start_s: float | None = None, end_s: float | None = None) -> "Capture":
        """The capture restricted to ``[start_s, end_s]`` [s], times re-based to 0."""
        t = self.times
        lo = 0 if start_s is None else int(np.searchsorted(t, start_s - 1e-9))
        hi = len(t) if end_s is None else int(np.searchsorted(t, end_s + 1e-9))
        if hi - lo < 2:
            raise CaptureError(self.source, "start_s/end_s", f"window [{start_s}, {end_s}] s holds fewer than 2 frames")
        return Capture(
            times=t[lo:hi] - t[lo],
            points={k: v[lo:hi].copy() for k, v in self.points.items()},
            rate_hz=self.rate_hz,
            source=self.source,
            kind=self.kind,
            rotations={k: v[lo:hi].copy() for k, v in self.rotations.items()},
            notes=self.notes + ([f"window {t[lo]:.3f}-{t[hi - 1]:.3f} s"] if (lo or hi < len(t)) else []),
        )
