"""The pure heart of a session: what each frame is rendered for, and what the client's reports say about it.

No I/O, no clocks of its own, no GL: the session hands it the client's messages and the server's tick times, and
it answers with the pose to render and the ``frame`` message to send. It owns

- pose intake: the client's poses through its :class:`~server.protocol.convention.Convention` and tracking origin
  into the Unity frame (docs/conventions.md), into the predictor and the pose history, each answered with a
  :class:`PoseVerdict` (taken, or a repeated or older one: late when the poses may come unordered, else stale);
- the look-ahead target of each frame and the predictor call (a failing predictor renders the newest pose);
- the frames' records (what each frame was rendered from and for: its ``frame`` message is built from them), and
  from ``shown``: the M2P (client clock, ms) and the registration error of the frame
  (the pose it was rendered for against the client's pose at its shown time, interpolated from the poses received).

Times: client clock in ms unless named ``server_ms``; predictors are fed client time in seconds (``t_ms / 1000``).
Quaternions scalar last ``(x, y, z, w)``."""

from __future__ import annotations

import logging
import math
import statistics
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

import numpy as np

from predictor import quaternion_floats
from predictor.base import Predictor
from predictor.pose import Pose
from server.protocol import (
    DEFAULT_HEAD_ORIENTATION_XYZW,
    DEFAULT_HEAD_POSITION_M,
    UNITY,
    Convention,
    FoveationLayout,
    FrameMessage,
    PoseMessage,
    ProtocolError,
    Shown,
)
from server.protocol.viewport import DepthGrid, ViewportBox
from server.session.clock import ClockOffsetEstimator
from server.session.lookahead import LookaheadEstimator, tick_to_client_ms
from server.session.pose_history import PoseHistory

LOG = logging.getLogger("vvcast.session")

Vec3 = tuple[float, float, float]
QuatXYZW = tuple[float, float, float, float]

FRAME_RECORDS = 600  # frames remembered for `shown` (20 s at 30 fps)
PENDING_REGISTRATION = 300  # shown frames waiting for a pose after their shown time
RECENT = 90  # registration errors and pose ages in the statistics
RECENT_LOOKAHEADS = 30  # look-aheads of the last frames rendered, for stats.lookahead_ms
#: the poses the head's angular speed is taken over (ms): a few poses at 60-90 Hz, recent enough for a turn
SPEED_WINDOW_MS = 50.0


class PoseFate(Enum):
    """What became of one pose: taken; late (a repeated or older one while the poses may come unordered: dropped and
    counted); stale (the same from a client that sends them in order: its mistake, answered with an error)."""

    ACCEPTED = "accepted"
    LATE = "late"
    STALE = "stale"


@dataclass(frozen=True)
class PoseVerdict:
    """The planner's answer to one pose: its ``fate`` and, for a late or stale one, what was wrong with it (the
    ``stale_pose`` error a stale one is answered with)."""

    fate: PoseFate
    error: ProtocolError | None = None


ACCEPTED = PoseVerdict(PoseFate.ACCEPTED)


@dataclass
class FrameRecord:
    """What a rendered frame was rendered from and for (Unity frame), and how it was drawn: all its ``frame``
    message says."""

    pose_seq: int | None
    pose_t_ms: float | None
    lookahead_ms: float
    position_m: Vec3
    orientation_xyzw: QuatXYZW
    tick_server_ms: float  # server clock (ms) when the frame's render started: what its look-ahead aims from
    target_t_ms: float | None = None  # the client time it was predicted for (pose_t_ms + lookahead_ms)
    foveation: FoveationLayout | None = None  # how its eyes are packed; None: a whole frame
    content_frame: int | None = None  # the volumetric video's frame drawn; None: a static asset (or not drawn yet)
    viewport: tuple[ViewportBox, ...] | None = None  # the content boxes drawn; None: whole eyes
    depth: DepthGrid | None = None  # the depth grid read back; None: not asked for
    tick_to_sent_ms: float | None = None  # (sent - tick), ms: the server's part, once the encoder took it


@dataclass(frozen=True)
class PlannedFrame:
    """One frame to render: the pose (Unity, ``t_s`` the client time it aims for, s) and the ``frame`` message."""

    pose: Pose
    message: FrameMessage


@dataclass(frozen=True)
class ShownReport:
    """What one ``shown`` told: the frame's M2P (ms; None when it was rendered before the first pose)."""

    m2p_ms: float | None


class FramePlanner:
    """Plans frames from poses and learns from ``shown`` reports (see the module docstring)."""

    def __init__(
        self,
        predictor: Predictor,
        predictor_name: str,
        lookahead: LookaheadEstimator,
        clock: ClockOffsetEstimator,
        *,
        convention: Convention = UNITY,
        origin_m: Vec3 = (0.0, 0.0, 0.0),
        on_registration: Callable[[float, float], None] | None = None,
        label: str = "",
    ) -> None:
        """``origin_m``: the client's tracking origin in the content's space, in the client's convention (m).
        ``on_registration(angle_deg, position_m)`` is called for each frame scored."""
        self.predictor = predictor
        self.predictor_name = predictor_name
        self.lookahead = lookahead
        self.clock = clock
        self.convention = convention
        self.origin_m = convention.vector_to_unity(origin_m)
        self.on_registration = on_registration
        self.label = label
        self.history = PoseHistory()
        self.predictor_updates = 0
        self.prediction_failures = 0
        self.last_seq: int | None = None
        self.newest: tuple[int, float, Vec3, QuatXYZW] | None = None  # seq, t_ms, position (Unity), orientation
        self.frames: OrderedDict[int, FrameRecord] = OrderedDict()
        self.pending_registration: deque[tuple[float, FrameRecord]] = deque(maxlen=PENDING_REGISTRATION)
        self.registration: deque[tuple[float, float]] = deque(maxlen=RECENT)  # (angle deg, position m)
        self.pose_age_ms: deque[float] = deque(maxlen=RECENT)
        self.lookahead_used_ms: deque[float] = deque(maxlen=RECENT_LOOKAHEADS)

    # ---- the client's reports ---------------------------------------------------------------------------

    def set_predictor(self, predictor: Predictor, name: str) -> None:
        """Switch predictors live: the new one starts empty and is fed from the next pose on."""
        self.predictor = predictor
        self.predictor_name = name
        self.predictor_updates = 0

    def fix_lookahead(self, lat_ms: float | None) -> None:
        self.lookahead.fix(lat_ms)
        self.lookahead_used_ms.clear()  # stats report the new mode's look-ahead only

    def on_pose(self, msg: PoseMessage, unordered: bool = False) -> PoseVerdict:
        """Take one pose (client convention), or not: a repeated or older one than the last taken is not taken, and
        is ``LATE`` when ``unordered`` (the poses may come out of order: a poses' data channel is open) else
        ``STALE``."""
        error = self._out_of_order(msg)
        if error is not None:
            return PoseVerdict(PoseFate.LATE if unordered else PoseFate.STALE, error)
        p, orientation = self.convention.pose_to_unity(msg.position_m, msg.orientation_xyzw)
        o = self.origin_m
        position = (p[0] + o[0], p[1] + o[1], p[2] + o[2])
        self.last_seq = msg.seq
        self.newest = (msg.seq, msg.t_ms, position, orientation)
        self.history.add(msg.t_ms, position, orientation)
        self.predictor.update(msg.t_ms / 1000.0, np.array(position), np.array(orientation))
        self.predictor_updates += 1
        self._score_pending()
        return ACCEPTED

    def _out_of_order(self, msg: PoseMessage) -> ProtocolError | None:
        """What is wrong with ``msg`` when it repeats or comes before the last pose taken (``stale_pose``)."""
        if self.last_seq is not None and msg.seq <= self.last_seq:
            what = "duplicate" if msg.seq == self.last_seq else "out of order"
            return ProtocolError("stale_pose", f"pose.seq {msg.seq} is {what} (last accepted {self.last_seq})", "seq")
        if self.newest is not None and msg.t_ms <= self.newest[1]:
            return ProtocolError(
                "stale_pose", f"pose.t_ms {msg.t_ms} is not after the last pose's {self.newest[1]}", "t_ms"
            )
        return None

    def on_shown(self, msg: Shown) -> ShownReport:
        """Take one ``shown``; ProtocolError ``bad_field`` for an unknown frame or an implausible M2P."""
        record = self.frames.pop(msg.frame, None)
        if record is None:
            raise ProtocolError(
                "bad_field",
                f"shown.frame {msg.frame} was not sent in this session, was reported already, or is too old",
                "frame",
            )
        m2p_ms = None
        if record.pose_t_ms is not None:
            m2p_ms = msg.t_ms - record.pose_t_ms
            if not self.lookahead.add(m2p_ms):
                raise ProtocolError(
                    "bad_field",
                    f"shown.t_ms {msg.t_ms} gives an implausible M2P of {m2p_ms:.1f} ms for frame {msg.frame}",
                    "t_ms",
                )
        offset = self.clock.offset_ms
        if offset is not None:  # the current offset, the one the next targets are computed with
            tick_to_shown = msg.t_ms - tick_to_client_ms(record.tick_server_ms, offset)
            self.lookahead.add_tick_to_shown(tick_to_shown, record.tick_to_sent_ms)
        if record.pose_t_ms is not None and not msg.dropped:  # no pose yet, or never shown: no registration error
            self.pending_registration.append((msg.t_ms, record))
            self._score_pending()
        return ShownReport(m2p_ms)

    def _score_pending(self) -> None:
        """Registration error of shown frames whose shown time the received poses now cover."""
        newest = self.history.newest_ms
        while self.pending_registration and newest is not None and self.pending_registration[0][0] <= newest:
            t_ms, record = self.pending_registration.popleft()
            truth = self.history.at(t_ms)
            if truth is None:
                continue
            angle_deg = quaternion_floats.geodesic_angle_deg(record.orientation_xyzw, truth[1])
            dist_m = math.dist(record.position_m, truth[0])
            self.registration.append((angle_deg, dist_m))
            if self.on_registration is not None:
                self.on_registration(angle_deg, dist_m)

    # ---- frames -----------------------------------------------------------------------------------------

    def plan(self, number: int, tick_server_ms: float, foveation: FoveationLayout | None = None) -> PlannedFrame:
        """The pose to render frame ``number`` at and its ``frame`` message, for a render starting at server time
        ``tick_server_ms``: the newest pose predicted forward by the look-ahead (the default head before any).
        ``foveation``: how the frame's eyes will be packed (None: a whole frame)."""
        offset = self.clock.offset_ms
        tick_client_ms = None if offset is None else tick_to_client_ms(tick_server_ms, offset)
        if self.newest is None:
            seq, pose_t_ms, target_t_ms = None, None, None
            position, orientation = DEFAULT_HEAD_POSITION_M, DEFAULT_HEAD_ORIENTATION_XYZW
            lookahead_ms = self.lookahead.value_ms
        else:
            seq, pose_t_ms, position, orientation = self.newest
            lookahead_ms = self.lookahead.for_frame(pose_t_ms, tick_client_ms)
            target_t_ms = pose_t_ms + lookahead_ms
            self.lookahead_used_ms.append(lookahead_ms)
            if tick_client_ms is not None:
                self.pose_age_ms.append(tick_client_ms - pose_t_ms)
            if self.predictor_updates > 0:
                position, orientation = self._predict(target_t_ms, position, orientation)
        record = FrameRecord(
            seq, pose_t_ms, lookahead_ms, position, orientation, tick_server_ms, target_t_ms, foveation=foveation
        )
        self.frames[number] = record
        while len(self.frames) > FRAME_RECORDS:
            self.frames.popitem(last=False)
        t_s = 0.0 if target_t_ms is None else target_t_ms / 1000.0
        return PlannedFrame(Pose(t_s, np.array(position), np.array(orientation)), self._message(number, record))

    def rendered(
        self,
        number: int,
        content_frame: int | None,
        viewport: tuple[ViewportBox, ...] | None = None,
    ) -> None:
        """Frame ``number`` was drawn with the volumetric video's frame ``content_frame`` (None: a static asset),
        into the content boxes ``viewport`` (None: whole eyes); its depth grid, if asked for, comes after
        (:meth:`depth_reduced`)."""
        record = self.frames.get(number)
        if record is not None:
            record.content_frame = content_frame
            record.viewport = viewport

    def depth_reduced(self, number: int, depth: DepthGrid) -> None:
        """Frame ``number``'s depth grid, reduced after its render (server/render/worker.py); a frame dropped or
        forgotten meanwhile keeps no record, and nothing is kept."""
        record = self.frames.get(number)
        if record is not None:
            record.depth = depth

    def frame_message(self, number: int, server_ms: float | None = None) -> FrameMessage | None:
        """Frame ``number``'s ``frame`` message from its record, stamped with ``server_ms`` (the server's clock when
        the encoder took it, which also gives the look-ahead the server's part of its delay); None when no record
        of it is kept (too old, forgotten or shown)."""
        record = self.frames.get(number)
        if record is None:
            return None
        if server_ms is not None and record.tick_to_sent_ms is None:
            record.tick_to_sent_ms = server_ms - record.tick_server_ms
            self.lookahead.add_tick_to_sent(record.tick_to_sent_ms)
        return self._message(number, record, server_ms)

    def _message(self, number: int, record: FrameRecord, server_ms: float | None = None) -> FrameMessage:
        """The ``frame`` message of ``record``: its pose in the client's convention, the client's origin removed."""
        position, o = record.position_m, self.origin_m
        out_p, out_q = self.convention.pose_from_unity(
            (position[0] - o[0], position[1] - o[1], position[2] - o[2]), record.orientation_xyzw
        )
        return FrameMessage(
            number,
            record.pose_seq,
            record.pose_t_ms,
            round(record.lookahead_ms, 3),
            record.target_t_ms,
            out_p,
            out_q,
            server_ms=server_ms,
            foveation=record.foveation,
            content_frame=record.content_frame,
            viewport=record.viewport,
            depth=record.depth,
        )

    def _predict(self, target_t_ms: float, position: Vec3, orientation: QuatXYZW) -> tuple[Vec3, QuatXYZW]:
        try:
            predicted = self.predictor.predict(target_t_ms / 1000.0)
            p = predicted.position_m
            q = predicted.orientation_xyzw
            return (float(p[0]), float(p[1]), float(p[2])), (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
        except Exception:  # a predictor bug must not stop the video: render the newest pose
            self.prediction_failures += 1
            if self.prediction_failures == 1:
                LOG.exception(
                    "session %s: predictor %s failed; rendering unpredicted poses", self.label, self.predictor_name
                )
            return position, orientation

    def angular_speed_deg_s(self) -> float:
        """The head's angular speed (deg/s) over the last :data:`SPEED_WINDOW_MS` of received poses (0 before two)."""
        return self.history.angular_speed_deg_s(SPEED_WINDOW_MS)

    def forget(self, number: int) -> None:
        """Frame ``number`` was dropped before it was sent: no ``shown`` will come for it."""
        self.frames.pop(number, None)

    # ---- what it measured -------------------------------------------------------------------------------

    def lookahead_p50_ms(self) -> float:
        """The median look-ahead of the last frames rendered (it varies per frame with the pose's age at the tick);
        the fixed one, or the fallback, before any."""
        if self.lookahead.fixed_ms is not None or not self.lookahead_used_ms:
            return self.lookahead.value_ms
        return statistics.median(self.lookahead_used_ms)
