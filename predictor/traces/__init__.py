"""Head-motion traces: the value type, one reader per file format and the loader that picks among them.

- :mod:`~predictor.traces.types`: :class:`Trace` and the errors and warnings every reader raises;
- :mod:`~predictor.traces.formats`: the formats' names and header columns (no numpy: command parsers use it);
- :mod:`~predictor.traces.pose_csv`: HoloLens raw and vvcast files (one pose per line), reader and writer;
- :mod:`~predictor.traces.eyenavgs` and :mod:`~predictor.traces.eyenavgs_scenes`: EyeNavGS raw recordings and the
  dataset's scene settings;
- :mod:`~predictor.traces.loader`: :func:`~predictor.traces.loader.load_trace` (detects a file's format from its
  header and hands it to its reader) and the loading of whole directories;
- :mod:`~predictor.traces.sampling`: the pose at any time of a trace, and its gaps;
- :mod:`~predictor.traces.options`: the ``--format`` / ``--scene-settings`` options of the commands that read traces.

Imports go one way: the readers use ``types`` and ``csv_rows``; only the loader knows every reader. The package's
``__init__`` imports nothing, so that building a command's parser (``options``) loads no numpy.
"""
