"""Scoring a run's samples (headset.score.capture) once the run is over: per sample and eye, the shown picture rebuilt
as the headset displays it (headset.score.reconstruct), the reference at the true pose (headset.score.reference) and
the metrics (headset.score.metrics), in a pool of processes (one GL context and one reference renderer each).

A sample that cannot be scored is counted and named with its reason (no frame metadata, outside the trace, the
content frame missing), never skipped silently. Each scored eye also leaves a preview beside the pictures,
``views/NNNNNN-eE.png``: reference | shown | FLIP map (magma), side by side, for the report's worst frames.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from headset.score.metrics import EyeScore, pixels_per_degree, score_eye
from headset.score.reference import ContentMissing, EyeSpec, ReferenceRenderer
from headset.score.runfile import ScoreData

#: each preview panel is at most this wide (px)
PREVIEW_WIDTH_PX = 480
PREVIEWS = "views"
#: with ``workers`` 0, no more processes than one per this many samples
SAMPLES_PER_WORKER = 8


@dataclass(frozen=True)
class ScoreOptions:
    """How to score: the reprojection method (None: the run's own), whether FLIP runs (the costly metric),
    previews, and how many processes."""

    reprojection: str | None = None
    flip: bool = True
    previews: bool = True
    workers: int = 0  # 0: one per core, at most 2
    backend: str = "auto"


def eye_specs(header: dict[str, Any]) -> list[EyeSpec]:
    """The eyes of a frames file's header at their full requested size."""
    out = []
    for eye in header["eyes"]:
        projection = np.asarray(eye["projection"], dtype=float).reshape(4, 4)
        out.append(EyeSpec(int(eye["width_px"]), int(eye["height_px"]), projection, tuple(eye["eye_offset_m"])))
    return out


def content_pose(
    header: dict[str, Any], position_m: list[float], orientation_xyzw: list[float]
) -> tuple[np.ndarray, np.ndarray]:
    """A head pose of the session's convention as the server renders it: Unity, the tracking origin added
    (server/session/planner.py)."""
    from server.protocol.convention import convention

    conv = convention(str(header.get("convention", "unity")))
    p_u, q_u = conv.pose_to_unity(tuple(position_m), tuple(orientation_xyzw))
    origin = conv.vector_to_unity(tuple(header.get("origin_m", (0.0, 0.0, 0.0))))
    return np.asarray(p_u, dtype=float) + np.asarray(origin, dtype=float), np.asarray(q_u, dtype=float)


# ----- in each scoring process -----
_STATE: dict[str, Any] = {}


def _init(asset_path: str, header: dict[str, Any], folder: str, options: ScoreOptions) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _STATE.update(
        renderer=ReferenceRenderer(Path(asset_path), backend=options.backend),
        header=header,
        folder=Path(folder),
        options=options,
        eyes=eye_specs(header),
    )


def _sample_skip(sample: dict[str, Any]) -> str | None:
    if sample.get("frame") is None:
        return "frame tag unreadable"
    if sample.get("meta") is None:
        return "no frame metadata"
    if sample.get("true_orientation_xyzw") is None:
        return "display time outside the trace"
    return None


def score_sample(sample: dict[str, Any]) -> dict[str, Any]:
    """One sample's per-eye scores (or the reason it was not scored); runs in a scoring process."""
    from PIL import Image

    from headset.score.reconstruct import EyeView, reconstruct_eye
    from headset.score.viewport import ViewportError, parse_depth, parse_viewport
    from server.protocol.errors import ProtocolError
    from server.protocol.foveation import FoveationLayout

    state = _STATE
    header, options = state["header"], state["options"]
    keys = ("display_ms", "trace_t_s", "frame", "session", "held_periods", "picture")
    out: dict[str, Any] = {k: sample.get(k) for k in keys}
    skip = _sample_skip(sample)
    if skip is not None:
        return out | {"skipped": skip}
    meta = sample["meta"]
    content_frame = meta.get("content_frame")
    picture = np.asarray(Image.open(state["folder"] / sample["picture"]).convert("RGB"))
    try:  # the frame's foveation layout, refused as the client refuses it
        layout = None if meta.get("foveation") is None else FoveationLayout.parse(meta["foveation"])
    except ProtocolError as exc:
        return out | {"skipped": f"refused: {exc}"}
    method = options.reprojection or header.get("reprojection", "rotation")
    background = header.get("background_rgba")
    eyes: list[EyeSpec] = state["eyes"]
    position_m, orientation_xyzw = content_pose(header, sample["true_position_m"], sample["true_orientation_xyzw"])
    try:  # the frame's content boxes and depth grid, refused as the client refuses them
        video_size = (picture.shape[1], picture.shape[0])
        eye_size = (eyes[0].width_px, eyes[0].height_px)
        viewport = parse_viewport(meta.get("viewport"), len(eyes), eye_size, video_size, meta.get("foveation"))
        depth = parse_depth(meta.get("depth"), len(eyes))
    except ViewportError as exc:
        return out | {"skipped": f"refused: {exc}"}
    if method == "depth" and depth is None:
        return out | {"skipped": "no depth grid with the frame (the replay did not ask for depth)"}
    scores = []
    for index, spec in enumerate(eyes):
        try:
            reference = state["renderer"].render_eye(content_frame, position_m, orientation_xyzw, spec)
        except ContentMissing as exc:
            return out | {"skipped": f"content missing: {exc}"}
        view = EyeView(
            spec.width_px,
            spec.height_px,
            spec.projection,
            tuple(meta["orientation"]),
            tuple(sample["true_orientation_xyzw"]),
            convention=str(header.get("convention", "unity")),
            blend_mode=header.get("blend_mode"),
            rendered_position_m=tuple(meta.get("position") or (0.0, 0.0, 0.0)),
            display_position_m=tuple(sample["true_position_m"]),
            eye_offset_m=tuple(spec.eye_offset_m),
        )
        shown = reconstruct_eye(
            picture,
            index,
            len(eyes),
            layout,
            view,
            method,
            None if background is None else tuple(background),
            viewport=viewport,
            depth_m=None if depth is None else depth[index],
        )
        ref = reference.astype(np.float32) / 255.0
        displayed = _displayed(shown)
        ppd = pixels_per_degree(spec.projection, spec.height_px) if options.flip else None
        covered = shown.covered if method == "depth" or viewport is not None else quad_coverage(view, method)
        score, error = score_eye(ref, displayed, np.asarray(shown.valid, dtype=bool), ppd, covered)
        row = _row(score)
        row["content_density"] = content_density(picture, index, len(eyes), layout, viewport, spec, ref, shown.valid)
        if options.previews:
            row["preview"] = _preview(state["folder"], sample["picture"], index, ref, displayed, error)
        scores.append(row)
    return out | {"eyes": scores, "method": method}


def content_density(
    picture: np.ndarray,
    eye: int,
    eyes: int,
    layout: Any,
    viewport: dict[int, Any] | None,
    spec: EyeSpec,
    reference: np.ndarray,
    valid: np.ndarray,
) -> float | None:
    """The shown picture's pixel density on the content: video pixels per eye pixel of area (1: full resolution),
    as the frame unpacks them (foveation layout, content box) at the reference's content pixels, averaged over
    them; content outside the frame's box counts 0. None when the reference shows no content."""
    from headset.score.metrics import content_mask
    from headset.score.video_texture import VideoTexture

    wanted = content_mask(reference) & np.asarray(valid, dtype=bool)
    if not wanted.any():
        return None
    if viewport is not None and eye not in viewport:
        return 0.0
    placement = None if viewport is None else viewport[eye]
    box = (0, 0, spec.width_px, spec.height_px) if placement is None else placement.box
    cols, rows = VideoTexture(picture, eye, eyes, layout, placement).axis_density(box, spec.width_px, spec.height_px)
    ys, xs = np.nonzero(wanted)
    return float(np.mean(rows[ys] * cols[xs]))


def quad_coverage(view: Any, method: str) -> np.ndarray | None:
    """(H, W) bool: the eye's pixels that the frame's quad covers after the client's reprojection (the quad's
    corners through reconstruct.reprojection_matrix, as reconstruct draws it; None for ``none``: all of them)."""
    from headset.score.reconstruct import reprojection_matrix

    if method == "none":
        return None
    m = reprojection_matrix(view, method)
    # the vertex shader's clip = M (ax, ay, 1, 1): x, y and w as a homography of the quad's (ax, ay, 1), inverted
    hi = np.linalg.inv(np.array([[m[r, 0], m[r, 1], m[r, 2] + m[r, 3]] for r in (0, 1, 3)]))
    xs = ((np.arange(view.width_px) + 0.5) * (2.0 / view.width_px) - 1.0)[None, :]
    ys = -((np.arange(view.height_px) + 0.5) * (2.0 / view.height_px) - 1.0)[:, None]  # row 0 at the top
    s = hi[2, 0] * xs + hi[2, 1] * ys + hi[2, 2]
    safe = np.where(s > 0, s, 1.0)
    ax = (hi[0, 0] * xs + hi[0, 1] * ys + hi[0, 2]) / safe
    ay = (hi[1, 0] * xs + hi[1, 1] * ys + hi[1, 2]) / safe
    return (s > 0) & (np.abs(ax) <= 1.0) & (np.abs(ay) <= 1.0)


def _displayed(shown: Any) -> np.ndarray:
    """The shown eye as the display emits it, over black: ShownEye.rgb as it is (opaque: composited over the
    background colour; alpha-blend: premultiplied, black where the passthrough shows; additive: the light added)."""
    return np.asarray(shown.rgb, dtype=np.float32)


def _row(score: EyeScore) -> dict[str, Any]:
    row = asdict(score)
    row["holes_pct"] = None if score.holes_share is None else 100.0 * score.holes_share
    del row["holes_share"]
    shift = row.pop("reg_shift_px")
    row["reg_dy_px"], row["reg_dx_px"] = (None, None) if shift is None else shift
    return row


def _preview(folder: Path, picture: str, eye: int, ref: np.ndarray, shown: np.ndarray, error: np.ndarray | None) -> str:
    from matplotlib import colormaps
    from PIL import Image

    h, w = ref.shape[:2]
    size = (min(PREVIEW_WIDTH_PX, w), max(1, round(h * min(PREVIEW_WIDTH_PX, w) / w)))

    def small(rgb: np.ndarray) -> Image.Image:
        return Image.fromarray((np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)).resize(size, Image.BILINEAR)

    images = [small(ref), small(shown)]
    if error is not None:  # the map shrunk first, then coloured: the colour map on a full-size eye costs more
        shrunk = np.asarray(Image.fromarray(error.astype(np.float32), mode="F").resize(size, Image.BILINEAR))
        images.append(small(colormaps["magma"](np.clip(shrunk, 0.0, 1.0))[..., :3]))
    sheet = Image.new("RGB", (size[0] * len(images), size[1]))
    for i, image in enumerate(images):
        sheet.paste(image, (i * size[0], 0))
    name = f"{PREVIEWS}/{Path(picture).stem}-e{eye}.png"
    path = folder / name
    path.parent.mkdir(exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.png")
    sheet.save(tmp)
    os.replace(tmp, path)
    return name


def _close() -> None:
    renderer = _STATE.pop("renderer", None)
    if renderer is not None:
        renderer.close()


# ----- the whole run -----
def score_run(data: ScoreData, asset_path: Path, options: ScoreOptions) -> list[dict[str, Any]]:
    """Every sample's result, in the samples' order (processes: ``options.workers``, 0 = min(2, cores))."""
    # a process costs seconds to start (imports, a GL context, the asset): one per SAMPLES_PER_WORKER samples
    workers = options.workers or min(2, os.cpu_count() or 1, math.ceil(len(data.samples) / SAMPLES_PER_WORKER))
    args = (str(asset_path), data.header, str(data.folder), options)
    if workers <= 1 or len(data.samples) <= 1:
        _init(*args)
        try:
            return [score_sample(s) for s in data.samples]
        finally:
            _close()
    context = multiprocessing.get_context("spawn")  # no fork of a process with threads and a GL context
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init, initargs=args) as pool:
        return list(pool.map(score_sample, data.samples))


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def summarize_seen(
    results: list[dict[str, Any]], data: ScoreData, score_s: float, method: str, window_s: float | None
) -> dict[str, Any]:
    """``summary.seen``: the means over every scored eye of every scored sample, registration p50/p95, and what
    was not scored and why; ``window_s`` is the run's measurement window (the samples' span)."""
    eyes = [e for r in results for e in r.get("eyes", [])]
    skipped = [r for r in results if "skipped" in r]
    reasons: dict[str, int] = {}
    for r in skipped:
        key = r["skipped"].split(":")[0]
        reasons[key] = reasons.get(key, 0) + 1
    regs = [e["reg_px"] for e in eyes if e["reg_px"] is not None]
    minutes = window_s / 60.0 if window_s else None
    scored = len(results) - len(skipped)
    return {
        "flip_mean": _mean([e["flip_mean"] for e in eyes if e["flip_mean"] is not None]),
        "psnr_db": _mean([e["psnr_db"] for e in eyes if e["psnr_db"] is not None]),
        "holes_pct": _mean([e["holes_pct"] for e in eyes if e["holes_pct"] is not None]),
        "content_density": _mean([e["content_density"] for e in eyes if e.get("content_density") is not None]),
        "reg_px_p50": _pct(regs, 50),
        "reg_px_p95": _pct(regs, 95),
        "frames_scored": scored,
        "frames_per_minute": scored / minutes if minutes else None,
        "eyes": len(data.eyes),
        "samples": len(results),
        "held": sum(1 for r in results if "eyes" in r and (r.get("held_periods") or 0) > 0),
        "not_scored": reasons,
        # the first few by name (display time, frame number, why), so that none is dropped silently
        "not_scored_frames": [
            {"display_ms": r["display_ms"], "frame": r["frame"], "reason": r["skipped"]} for r in skipped[:20]
        ],
        "reprojection": method,
        "score_every": data.header.get("score_every"),
        "display_hz": data.header.get("display_hz"),
        "score_s": score_s,
    }
