"""The poses a session received, kept for a few seconds, so that the client's pose at any recent client time
can be interpolated (position linearly, orientation by SLERP): the ground truth for the server-side
registration error of each shown frame. Unity frame, quaternions scalar last (x, y, z, w), times client ms."""

from __future__ import annotations

import bisect
from collections import deque

from predictor import quaternion_floats

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class PoseHistory:
    """Received poses in time order, at most ``span_ms`` old (relative to the newest) and at most ``max_poses`` of
    them (a client that stamps its poses microseconds apart cannot grow the history without bound)."""

    def __init__(self, span_ms: float = 5000.0, max_poses: int = 2048) -> None:
        self.span_ms = span_ms
        self.max_poses = max_poses
        self._t: deque[float] = deque()
        self._p: deque[Vec3] = deque()
        self._q: deque[Quat] = deque()

    def add(self, t_ms: float, position_m: Vec3, orientation_xyzw: Quat) -> None:
        if self._t and t_ms <= self._t[-1]:
            raise ValueError(f"pose at {t_ms} ms is not after the newest one ({self._t[-1]} ms)")
        self._t.append(t_ms)
        self._p.append(position_m)
        self._q.append(orientation_xyzw)
        while self._t[0] < t_ms - self.span_ms or len(self._t) > self.max_poses:
            self._t.popleft()
            self._p.popleft()
            self._q.popleft()

    @property
    def newest_ms(self) -> float | None:
        return self._t[-1] if self._t else None

    def at(self, t_ms: float) -> tuple[Vec3, Quat] | None:
        """The pose at ``t_ms`` interpolated between the two poses around it; None outside the history."""
        if not self._t or t_ms < self._t[0] or t_ms > self._t[-1]:
            return None
        i = bisect.bisect_left(self._t, t_ms)
        if self._t[i] == t_ms:
            return self._p[i], self._q[i]
        t0, t1 = self._t[i - 1], self._t[i]
        u = (t_ms - t0) / (t1 - t0)
        p0, p1 = self._p[i - 1], self._p[i]
        p = (p0[0] + u * (p1[0] - p0[0]), p0[1] + u * (p1[1] - p0[1]), p0[2] + u * (p1[2] - p0[2]))
        return p, quaternion_floats.slerp(self._q[i - 1], self._q[i], u)

    def angular_speed_deg_s(self, window_ms: float) -> float:
        """The head's angular speed (deg/s) over the last ``window_ms`` of poses: the angle from the pose
        ``window_ms`` before the newest to the newest, over that time (over the whole history when it is shorter);
        0 with fewer than two poses."""
        if len(self._t) < 2:
            return 0.0
        newest_ms = self._t[-1]
        start_ms = max(self._t[0], newest_ms - window_ms)
        then = self.at(start_ms)
        if then is None or newest_ms <= start_ms:
            return 0.0
        angle_deg = quaternion_floats.geodesic_angle_deg(then[1], self._q[-1])
        return angle_deg * 1000.0 / (newest_ms - start_ms)

    def __len__(self) -> int:
        return len(self._t)
