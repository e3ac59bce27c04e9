"""Scoring the picture the viewer sees against a reference render at the true pose (docs/replay.md,
"Seen-picture score").

- capture: during ``vvcast replay --score``, the sampled display periods' pictures and the frames file (RUN.score/);
- wiring: the capture's place in a replay (the setup, the eyes, the hello's view);
- reconstruct: the shown picture as the headset displays it (unpacked, scaled up, reprojected, composited);
- reference: the same content frame drawn by server.render at the true pose, full size, untagged;
- metrics: FLIP, PSNR-Y, holes and registration of one eye;
- scoring: every sample in a pool of processes, and ``summary.seen``;
- runfile: a saved run's scoring data read back, with one clear error for each fault;
- rescore, cli: score a run and write it; ``vvcast score``.

Only ``capture`` and ``wiring`` are imported while a replay runs; the rest once it is over."""
