"""`rangebench view`: open a run's Rerun recording in the viewer."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import typer

from rangebench.commands._common import JSON_OPTION, emit, err_console
from rangebench.errors import RangebenchError


def viewer_env() -> dict:
    """Environment for the viewer: imageio-ffmpeg's ffmpeg first on PATH, because the
    Rerun viewer decodes H.264 ``AssetVideo`` through an ``ffmpeg`` executable."""
    env = dict(os.environ)
    try:
        import imageio_ffmpeg

        exe = Path(imageio_ffmpeg.get_ffmpeg_exe())
    except Exception:  # no bundled binary: fall back to whatever ffmpeg is on PATH
        return env
    # imageio-ffmpeg's binary has a versioned name; the viewer looks for "ffmpeg", so a
    # link named ffmpeg goes into rangebench's cache and that folder first on PATH.
    from rangebench.env import cache_dir

    link_dir = cache_dir() / "bin"
    link_dir.mkdir(parents=True, exist_ok=True)
    link = link_dir / "ffmpeg"
    if not link.exists() or link.resolve() != exe.resolve():
        link.unlink(missing_ok=True)
        link.symlink_to(exe)
    env["PATH"] = f"{link_dir}{os.pathsep}{env.get('PATH', '')}"
    return env


def register(app: typer.Typer) -> None:
    @app.command("view")
    def view_cmd(
        run: Path = typer.Argument(None, help="Run folder or .rrd file (default: the most recent run)."),
        check: bool = typer.Option(False, "--check", help="Only verify the recording (rerun rrd verify) and list "
                                                          "its entities; do not open a viewer."),
        as_json: bool = JSON_OPTION,
    ):
        """Open run.rrd in the Rerun viewer (spawns the venv's `rerun`; puts an ffmpeg on PATH for H.264)."""
        from rangebench.runio import latest_run, runs_root
        from rangebench.viz.recording import read_entities, rerun_executable, verify_rrd

        if run is None:
            run = latest_run()
            if run is None:
                raise RangebenchError(f"no run folder under {runs_root()}; pass RUN")
        rrd = run if run.suffix == ".rrd" else run / "run.rrd"
        if not rrd.exists():
            raise RangebenchError(f"{rrd}: recording not found (run `rangebench eval --run {run}` first)")
        if rrd.stat().st_size == 0:
            raise RangebenchError(f"{rrd}: empty recording (0 bytes): the run that wrote it did not finish; rerun it")
        if check:
            ok, text = verify_rrd(rrd)
            if not ok:
                raise RangebenchError(f"{rrd}: rerun rrd verify failed: {text.splitlines()[-1] if text else ''}")
            ents = read_entities(rrd)
            emit({"rrd": str(rrd), "verified": True, "entities": {k: v["rows"] for k, v in sorted(ents.items())}},
                 as_json)
            return
        env = viewer_env()
        exe = rerun_executable()
        proc = subprocess.Popen([str(exe), str(rrd)], env=env, start_new_session=True)
        if not as_json:
            err_console.print(f"opened {rrd} in the Rerun viewer (pid {proc.pid})")
        emit({"rrd": str(rrd), "viewer_pid": proc.pid, "ffmpeg_on_path": "ffmpeg" in env.get("PATH", "") or None},
             as_json, lambda r: None)
