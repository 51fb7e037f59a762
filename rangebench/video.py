"""Video I/O through PyAV (H.264 via libx264): the only module that opens video files."""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path
from typing import Iterator

import numpy as np

from rangebench.errors import file_error

# libx264's frame threads, fixed: its automatic count (1.5x the CPUs the process can see)
# changes the bitstream, so the same frames gave other clip.mp4 / composite.mp4 bytes on
# a machine with another number of cores or under taskset. x264 is deterministic for a
# given thread count whatever the cores it runs on. Part of the footage cache key
# (``ENCODER_ID``): footage encoded otherwise is not reused.
X264_THREADS = 4
ENCODER_ID = f"libx264-threads{X264_THREADS}"


class VideoWriter:
    """Write RGB frames (H, W, 3) uint8 to an H.264 mp4.

    The same frames give the same bytes on any machine with the same PyAV/libx264:
    ``threads`` (default ``X264_THREADS``) is fixed, never libx264's automatic count.

    Writes to ``<path>.partial`` and renames on ``close()`` so that a killed run never
    leaves a half-written file under the final name. Use as a context manager; on an
    exception the partial file is removed.
    """

    def __init__(self, path: str | Path, fps: float, width_px: int, height_px: int, *,
                 crf: int = 23, preset: str = "veryfast", bitrate_bps: int | None = None,
                 gop: int | None = None, threads: int = X264_THREADS):
        import av

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(self.path.name + ".partial")
        self._container = av.open(str(self._tmp), mode="w", format="mp4")
        self._stream = self._container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
        self._stream.width, self._stream.height = int(width_px), int(height_px)
        self._stream.pix_fmt = "yuv420p"
        opts = {"preset": preset}
        if bitrate_bps:
            self._stream.bit_rate = int(bitrate_bps)
        else:
            opts["crf"] = str(crf)
        # Rerun's AssetVideo wants no B-frames; a fixed GOP keeps seeking cheap.
        opts["bf"] = "0"
        if gop:
            opts["g"] = str(gop)
        self._stream.options = opts
        if int(threads) < 1:
            raise ValueError(f"threads must be >= 1 (0, libx264's automatic count, depends on the machine), got {threads}")
        self._stream.codec_context.thread_count = int(threads)
        self.n_frames = 0
        self._closed = False

    def write(self, frame_rgb: np.ndarray) -> None:
        import av

        if frame_rgb.shape != (self._stream.height, self._stream.width, 3):
            raise ValueError(f"frame must be ({self._stream.height}, {self._stream.width}, 3), got {frame_rgb.shape}")
        vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame_rgb, dtype=np.uint8), format="rgb24")
        for packet in self._stream.encode(vf):
            self._container.mux(packet)
        self.n_frames += 1

    def close(self) -> Path:
        if not self._closed:
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()
            os.replace(self._tmp, self.path)
            self._closed = True
        return self.path

    def abort(self) -> None:
        if not self._closed:
            try:
                self._container.close()
            finally:
                self._tmp.unlink(missing_ok=True)
                self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()


def probe(path: str | Path) -> dict:
    """``{"n_frames", "fps", "width_px", "height_px", "codec"}`` of a video; one clear error
    when the file is missing or not a readable video."""
    import av

    path = Path(path)
    if not path.exists():
        raise file_error(path, "video file not found")
    try:
        with av.open(str(path)) as c:
            if not c.streams.video:
                raise file_error(path, "no video stream in file")
            s = c.streams.video[0]
            n = s.frames
            if not n:
                n = sum(1 for _ in c.demux(s) if _.size)
            return {"n_frames": int(n), "fps": float(s.average_rate or s.guessed_rate or 30),
                    "width_px": int(s.codec_context.width), "height_px": int(s.codec_context.height),
                    "codec": s.codec_context.name}
    except av.error.FFmpegError as e:  # type: ignore[attr-defined]
        raise file_error(path, f"not a readable video ({e.__class__.__name__}: {e})") from None


def iter_frames(path: str | Path, start: int = 0, stop: int | None = None, stride: int = 1) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(frame_index, rgb (H, W, 3) uint8)`` for frames in ``range(start, stop, stride)``.

    Frame-accurate: a clip of constant frame rate whose timestamps count frames (ours)
    is entered at the keyframe before ``start``; any other clip is decoded from its
    first frame. A corrupt stream ends with one clear error.
    """
    import av

    path = Path(path)
    if not path.exists():
        raise file_error(path, "video file not found")
    try:
        with av.open(str(path)) as c:
            s = c.streams.video[0]
            s.thread_type = "AUTO"
            index = _seek_near(c, s, start) if start > 0 else (lambda frame, k: k)
            for k, frame in enumerate(c.decode(s)):
                i = index(frame, k)
                if i is None:  # timestamps do not count frames after all: decode from the start
                    yield from _sequential(path, start, stop, stride)
                    return
                if stop is not None and i >= stop:
                    break
                if i >= start and (i - start) % stride == 0:
                    yield i, frame.to_ndarray(format="rgb24")
    except av.error.FFmpegError as e:  # type: ignore[attr-defined]
        raise file_error(path, f"video could not be decoded ({e})") from None


def _sequential(path: Path, start: int, stop: int | None, stride: int):
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        s.thread_type = "AUTO"
        for i, frame in enumerate(c.decode(s)):
            if stop is not None and i >= stop:
                break
            if i >= start and (i - start) % stride == 0:
                yield i, frame.to_ndarray(format="rgb24")


def _seek_near(c, s, start: int):
    """Seek to the keyframe at or before frame ``start`` when the stream's timestamps are
    frame counts of a constant rate; returns ``index(frame, k)`` -> frame index (None when
    a timestamp is not on the frame grid). Without usable timestamps nothing is sought and
    frames are counted from the first."""
    rate, tb = s.average_rate, s.time_base
    if not rate or not tb or s.guessed_rate != rate or s.start_time is None:
        return lambda frame, k: k
    t0 = s.start_time

    def index(frame, k):
        if frame.pts is None:
            return None
        x = float((frame.pts - t0) * tb * rate)
        return int(round(x)) if abs(x - round(x)) < 1e-3 else None

    c.seek(t0 + int(start / (rate * tb)), stream=s, backward=True, any_frame=False)
    return index


def read_frame(path: str | Path, index: int) -> np.ndarray:
    """Decode one frame (sequential decode up to it)."""
    for _, f in iter_frames(path, index, index + 1):
        return f
    raise file_error(path, f"has no frame {index}")


def concat_videos(paths: list[str | Path], out_path: str | Path) -> Path:
    """Join H.264 mp4 files of identical encoding into one, without re-encoding
    (packets remuxed, timestamps offset). Written to ``<out>.partial`` and renamed."""
    import av

    out_path = Path(out_path)
    tmp = out_path.with_name(out_path.name + ".partial")
    inputs = [av.open(str(p)) for p in paths]
    try:
        out = av.open(str(tmp), "w", format="mp4")
        try:
            ost = out.add_stream_from_template(inputs[0].streams.video[0])
            offset = 0
            for c in inputs:
                s = c.streams.video[0]
                end = offset
                for pk in c.demux(s):
                    if pk.dts is None:
                        continue
                    pk.pts += offset
                    pk.dts += offset
                    end = max(end, pk.pts + (pk.duration or 0))
                    pk.stream = ost
                    out.mux(pk)
                offset = end
        finally:
            out.close()
        os.replace(tmp, out_path)
    finally:
        for c in inputs:
            c.close()
        tmp.unlink(missing_ok=True)
    return out_path
