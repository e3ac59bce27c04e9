"""Speed measurements and the predictor fits. Run each from the repository root as ``python -m benchmarks.NAME``
(``python -m benchmarks.e2e.run_e2e``); benchmarks.crossval holds what the fits share."""
