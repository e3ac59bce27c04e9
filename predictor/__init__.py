"""Head-pose prediction for vvcast: traces, predictors, metrics and the offline evaluation.

Pure numpy/scipy: nothing here opens a socket or a GL context.

Conventions at every API boundary of this package (see docs/conventions.md):
- time in seconds (``t_s``), position in metres (``position_m``),
- orientation as a unit quaternion in scalar-last order ``(x, y, z, w)`` (``orientation_xyzw``),
- the HoloLens/Unity frame: left-handed, +y up, +z forward.
"""
