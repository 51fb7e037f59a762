"""Live replay: an evaluated run replayed in step with live (or logged) MAVLink telemetry,
distances recomputed from the live camera pose, a rolling detection rate by distance
(``rangebench replay``; writes ``replay.json``)."""

from rangebench.replay.run import ReplayConfig, detection_distances, load_replay_run, replay

__all__ = ["ReplayConfig", "detection_distances", "load_replay_run", "replay"]
