"""The cross-headset property of ``kalman``'s noise adaptation: what is fitted on one headset's
recordings holds on the other's, which a fixed measurement noise does not.

The orientation filter's two target correlations (predictor/noise_adaptation.py) are chosen on a small grid from
one headset's recordings, everything else at the fit's starting point (the fixed-noise HoloLens motion model), and
checked on the other headset's: HoloLens traces 1-10 -> the 11 Quest Pro recordings of the berlin scene (5 of them
at 36 Hz), and the 11 of the truck scene -> HoloLens (the first 20 s of each). A fixed noise chosen the same way on
the HoloLens (the fixed-noise filter, re-fitted) stays worse than ``cv`` on the Quest at 20 ms. Scored with the
batch filter (predictor/kalman_batch.py, tests/predictor/test_kalman_batch.py checks it against predictor/kalman.py)
through predictor/kalman_scoring.py, online protocol, geodesic angle, ratios of mean MAEs to ``cv``'s.
benchmarks/fit_adaptive_kalman.py fits everything this way, on whole recordings, for the table in
docs/predictors.md."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from predictor.kalman_scoring import ADAPTIVE_START as START
from predictor.kalman_scoring import LATS_S, Case, angle_maes, with_group
from predictor.traces.loader import load_traces

TARGETS = [(h, v) for h in (-0.2, -0.1, 0.0, 0.1) for v in (-0.3, -0.1, 0.1)]
FIXED_STD = (1e-4, 3e-4, 1e-3)
J20, J60 = LATS_S.index(0.02), LATS_S.index(0.06)
#: every recording's first 20 s (the whole recordings: benchmarks/fit_adaptive_kalman.py), to keep the test short
SECONDS = 20.0


def first(trace, seconds: float = SECONDS):
    """The first ``seconds`` of a recording (the adaptation settles within a few seconds)."""
    return trace.slice(0, int(np.searchsorted(trace.t_s, trace.t_s[0] + seconds)))


@pytest.fixture(scope="module")
def scored(hololens_dir, eyenavgs_dir):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # short last lines, lone last eye rows
        holo = list(load_traces([hololens_dir / f"{i}.csv" for i in range(1, 11)]).values())
        quest = list(load_traces([eyenavgs_dir / "berlin", eyenavgs_dir / "truck"]).values())
    holo = [Case.of(first(t), "hololens") for t in holo]
    quest = [Case.of(first(t), "quest") for t in quest]
    candidates = [with_group(START, "rot_targets", tg) for tg in TARGETS]
    fixed = [
        replace(
            START,
            rot_noise=None,
            rot_horizontal=replace(START.rot_horizontal, measurement_std=std),
            rot_vertical=replace(START.rot_vertical, measurement_std=std),
        )
        for std in FIXED_STD
    ]
    every = candidates + fixed
    return holo, quest, angle_maes(holo, every), angle_maes(quest, every)


def ratio(cases, maes, idx):
    """Per LAT and candidate: mean MAE over ``cases[idx]`` / cv's."""
    cv = np.mean([cases[i].cv[:, 1] for i in idx], axis=0)
    return maes[idx].mean(0) / cv[:, None]


def score(r):
    return r.mean(0)  # mean over LATs


def test_fitted_on_the_hololens_holds_on_the_quest_and_a_fixed_noise_does_not(scored):
    holo, quest, on_holo, on_quest = scored
    all_h = np.arange(len(holo))
    berlin = np.array([i for i, c in enumerate(quest) if c.trace.name.startswith("berlin/")])
    n = len(TARGETS)
    h_ratio, q_ratio = ratio(holo, on_holo, all_h), ratio(quest, on_quest, berlin)
    best = int(np.argmin(score(h_ratio[:, :n])))
    assert q_ratio[J60, best] <= 0.95 and q_ratio[J20, best] <= 1.0, (TARGETS[best], q_ratio[:, best])
    fixed = n + int(np.argmin(score(h_ratio[:, n:])))
    assert q_ratio[J20, fixed] > 1.0, (FIXED_STD[fixed - n], q_ratio[:, fixed])


def test_fitted_on_the_quest_holds_on_the_hololens(scored):
    holo, quest, on_holo, on_quest = scored
    truck = np.array([i for i, c in enumerate(quest) if c.trace.name.startswith("truck/")])
    n = len(TARGETS)
    best = int(np.argmin(score(ratio(quest, on_quest, truck)[:, :n])))
    h_ratio = ratio(holo, on_holo, np.arange(len(holo)))
    in_domain = int(np.argmin(score(h_ratio[:, :n])))
    assert h_ratio[J60, best] <= 0.95 and np.all(h_ratio[:, best] < 1.0), (TARGETS[best], h_ratio[:, best])
    assert h_ratio[J60, best] <= h_ratio[J60, in_domain] + 0.01  # as good as fitting on the HoloLens itself
