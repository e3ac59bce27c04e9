"""Predictor names -> classes, imported lazily so that naming one predictor never loads another's dependencies.

``make_predictor(name, **options)`` is what the server and ``vvcast eval`` use. The live server's default is
``kalman``. ``autoreg`` needs training data (``train_trace=PATH`` or ``model=``) and refuses without it.
"""

from __future__ import annotations

import importlib
from typing import Any

from predictor.base import Predictor

#: name -> "module:Class"
PREDICTORS: dict[str, str] = {
    "baseline": "predictor.baseline:BaselinePredictor",
    "kalman-paper": "predictor.kalman_paper:KalmanPaperPredictor",
    "autoreg": "predictor.autoreg:AutoRegPredictor",
    "cv": "predictor.cv:ConstantVelocityPredictor",
    "kalman": "predictor.kalman:KalmanPredictor",
}

DEFAULT_ONLINE = "kalman"


def available_predictors() -> list[str]:
    """Every registered name (whether or not its module is installed yet)."""
    return list(PREDICTORS)


def predictor_class(name: str) -> type[Predictor]:
    """The class registered as ``name``; ValueError naming the valid names, or saying what failed to import."""
    if name not in PREDICTORS:
        raise ValueError(f"unknown predictor {name!r}; choose from {', '.join(PREDICTORS)}")
    module_name, class_name = PREDICTORS[name].split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name != module_name:
            raise
        raise ValueError(f"predictor {name!r} is not available: its module {module_name} does not exist") from None
    try:
        cls = getattr(module, class_name)
    except AttributeError:
        raise ValueError(f"predictor {name!r} is not available: {module_name} has no {class_name}") from None
    return cls


def make_predictor(name: str, **options: Any) -> Predictor:
    """A new predictor registered as ``name``, constructed with ``options``."""
    return predictor_class(name)(**options)
