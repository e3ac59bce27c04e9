"""benchmarks.seen_grid's content-box verdicts: boxes against whole eyes from the viewport part's pairs only (the cap
part's runs, named ``KEY-boxes-cap3``, are judged on their own)."""

from __future__ import annotations

from benchmarks.seen_grid import viewport_verdicts


def _row(part: str, name: str, fps: float, flip: float, density: float) -> dict:
    return {"part": part, "name": name, "fps": fps, "flip_mean": flip, "content_density": density}


def test_boxes_against_eyes_take_the_viewport_pairs_not_the_capped_runs() -> None:
    rows = [
        _row("viewport", "hololens2-eyes", 58.0, 0.010, 0.10),
        _row("viewport", "hololens2-boxes", 58.0, 0.006, 0.40),
        _row("viewport", "hololens2-eyes-2", 58.0, 0.010, 0.10),
        _row("viewport", "hololens2-boxes-2", 56.0, 0.008, 0.20),
        _row("cap", "hololens2-eyes-cap3", 50.0, 0.020, 0.01),
        _row("cap", "hololens2-boxes-cap3", 10.0, 0.001, 9.00),
    ]
    held = dict(viewport_verdicts(rows, ["hololens2"]))
    fps = next(k for k in held if k.startswith("HoloLens 2 boxes"))
    assert fps.startswith("HoloLens 2 boxes 57.0 fps") and held[fps]  # the median of 58 and 56, not the capped 10
    density = next(k for k in held if "content density" in k)
    assert "0.3000 / 0.1000 = 3.00x" in density and held[density]
    flip = next(k for k in held if k.startswith("HoloLens 2 FLIP"))
    assert "0.0070 / 0.0100 = 0.70x" in flip and held[flip]
    cap = next(k for k in held if "3 Mbit/s" in k)
    assert "0.0010 / 0.0200" in cap and held[cap]
