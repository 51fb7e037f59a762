"""Tracking on pose detections.

Public API::

    from rangebench.track import ByteTrackAdapter, central_track

    bt = ByteTrackAdapter(fps=30)
    tracked = bt.update(dets)          # the same PoseDetections, track_id set (-1: no track)

    idx = central_track(dets_per_frame, (3840, 2160))   # [detection index or None] per frame

- ``ByteTrackAdapter``: ultralytics' ``BYTETracker`` used standalone on our detections;
  each returned detection keeps its own box, score and keypoints (the tracker only
  decides the ids), so keypoints stay attached to their track.
- ``central_track``: the paper's Resort tracker, a scale-tolerant greedy nearest-centroid
  tracker started on the central-most detection.
"""

from __future__ import annotations

from rangebench.track.bytetrack import ByteTrackAdapter
from rangebench.track.central import CentralTracker, central_track

__all__ = ["ByteTrackAdapter", "CentralTracker", "central_track"]
