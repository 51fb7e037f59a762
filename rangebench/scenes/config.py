"""Scene configuration schema (``scenes/*.yaml``), validated with pydantic.

A bad field becomes one line naming the file, the field and what was expected:
``scenes/x.yaml: camera.hfov_deg: expected a number in (0, 180), got 'wide'``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated, Literal, Union

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    PrivateAttr,
    Tag,
    ValidationError,
    field_validator,
    model_validator,
)

from rangebench.camera import MAX_FRAME_SIDE_PX
from rangebench.env import PROJECT_ROOT
from rangebench.errors import file_error
from rangebench.types import CameraModel

SCENES_DIR = PROJECT_ROOT / "scenes"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CameraConfig(_Strict):
    """Intrinsics: image size plus exactly one of ``hfov_deg``, ``dfov_deg`` or ``fx``.

    For user footage the size may be left out; it is read from the clip."""

    width_px: int | None = Field(default=None, gt=0, le=MAX_FRAME_SIDE_PX)  # up to 8K
    height_px: int | None = Field(default=None, gt=0, le=MAX_FRAME_SIDE_PX)
    hfov_deg: float | None = Field(default=None, gt=0, lt=180)
    dfov_deg: float | None = Field(default=None, gt=0, lt=180)
    fx: float | None = Field(default=None, gt=0)
    fy: float | None = Field(default=None, gt=0)
    cx: float | None = None
    cy: float | None = None
    distortion: list[float] = Field(default_factory=list)

    @model_validator(mode="after")
    def _one_focal(self):
        n = sum(v is not None for v in (self.hfov_deg, self.dfov_deg, self.fx))
        if n != 1:
            raise ValueError("give exactly one of hfov_deg, dfov_deg or fx")
        if len(self.distortion) not in (0, 4, 5, 8, 12, 14):
            raise ValueError("distortion must have 0, 4, 5, 8, 12 or 14 coefficients")
        return self

    def model(self, width_px: int | None = None, height_px: int | None = None) -> CameraModel:
        """The ``CameraModel`` at the configured size (or the given clip size)."""
        from rangebench.camera import intrinsics

        w = width_px or self.width_px
        h = height_px or self.height_px
        if not (w and h):
            raise ValueError("camera.width_px and camera.height_px are needed")
        return intrinsics(w, h, hfov_deg=self.hfov_deg, dfov_deg=self.dfov_deg, fx=self.fx, fy=self.fy,
                          cx=self.cx, cy=self.cy, distortion=tuple(self.distortion))


class GeoConfig(_Strict):
    """The world origin on the ground (local ENU frame reference)."""

    lat_deg: float = Field(default=47.3667, ge=-90, le=90)
    lon_deg: float = Field(default=8.5500, ge=-180, le=180)
    ground_alt_m: float = 400.0


class SunConfig(_Strict):
    azimuth_deg: float = Field(default=135.0, ge=0, lt=360)  # 0 = north, clockwise (compass)
    elevation_deg: float = Field(default=42.0, gt=5, le=90)


class FlightConfig(_Strict):
    """Drone path. ``transect``: straight line at ``speed_mps`` along ``heading_deg``;
    ``orbit``: circle of ``orbit_radius_m`` around ``orbit_center_xy_m``; ``hover``:
    station keeping with a slow drift (``speed_mps``) along ``heading_deg``. Altitude and
    gimbal pitch move together between their two values with period ``cycle_s``
    (first value at t = 0); yaw sweeps by ``yaw_sweep_deg`` around the path heading."""

    pattern: Literal["transect", "orbit", "hover"] = "transect"
    start_xy_m: tuple[float, float] = (0.0, -100.0)
    heading_deg: float = 0.0
    speed_mps: float = Field(default=2.5, ge=0, le=30)
    altitude_m: tuple[float, float] = (8.0, 20.0)
    gimbal_pitch_deg: tuple[float, float] = (-16.0, -28.0)
    cycle_s: float = Field(default=16.0, gt=0)
    yaw_sweep_deg: float = Field(default=10.0, ge=0, le=90)
    yaw_period_s: float = Field(default=23.0, gt=0)
    orbit_center_xy_m: tuple[float, float] = (0.0, 0.0)
    orbit_radius_m: float = Field(default=60.0, gt=0)

    @field_validator("altitude_m")
    @classmethod
    def _alt(cls, v):
        if min(v) < 1.0 or max(v) > 500:
            raise ValueError("altitudes must be within [1, 500] m")
        return v

    @field_validator("gimbal_pitch_deg")
    @classmethod
    def _pitch(cls, v):
        if min(v) < -90 or max(v) > 0:
            raise ValueError("gimbal pitch must be within [-90, 0] deg (negative = down)")
        return v


class SensorConfig(_Strict):
    """Sensor realism. Pixel quantities are given at the config resolution and scale
    with ``--size``."""

    noise_sigma_dn: float = Field(default=2.0, ge=0, le=30)
    blur_sigma_px: float = Field(default=0.7, ge=0, le=10)
    shutter_fraction: float = Field(default=0.5, ge=0, le=1)  # exposure / frame interval
    bitrate_mbps: float = Field(default=60.0, gt=0, le=400)  # at the config resolution


class MarkerConfig(_Strict):
    """A coloured disc painted on the ground (calibration / tests)."""

    xy_m: tuple[float, float]
    radius_m: float = Field(default=0.5, gt=0)
    rgb: tuple[int, int, int] = (235, 20, 20)


class ProceduralConfig(_Strict):
    world: Literal["park", "resort"] = "park"
    seed: int = 7
    extent_m: float = Field(default=480.0, ge=50, le=4000)
    texel_m: float = Field(default=0.15, ge=0.02, le=2.0)
    n_trees: int = Field(default=40, ge=0, le=500)
    n_benches: int = Field(default=14, ge=0, le=500)
    building: bool = True
    tree_belt: bool = True
    sun: SunConfig = SunConfig()
    flight: FlightConfig = FlightConfig()
    sensor: SensorConfig = SensorConfig()
    markers: list[MarkerConfig] = Field(default_factory=list)


class UserGroundConfig(_Strict):
    """Ground source of user footage: exactly one of a mask image (static camera), a mask
    video (one label frame per clip frame), the classical segmenter, or an ultralytics
    segmentation model. Mask pixel values are class ids named in ``classes``."""

    mask_image: Path | None = None
    mask_video: Path | None = None
    segmenter: Literal["classical"] | None = None
    model: Path | None = None
    classes: dict[int, str] = Field(default_factory=lambda: {0: "other", 1: "paved", 2: "grass"})
    ground_z_m: float = 0.0

    @model_validator(mode="after")
    def _one_source(self):
        n = sum(v is not None for v in (self.mask_image, self.mask_video, self.segmenter, self.model))
        if n != 1:
            raise ValueError("give exactly one of mask_image, mask_video, segmenter, model")
        return self


class UserTelemetryConfig(_Strict):
    """``telemetry: {file: flight.SRT, altitude_m: 50}``: the telemetry file and values the
    user gives for what it lacks (used for every sample, stated as user-given)."""

    file: Path
    altitude_m: float | None = Field(default=None, gt=0, le=50_000)  # the height flown above the ground
    pitch_deg: float | None = Field(default=None, ge=-90, le=90)  # the camera pitch (-90 = straight down)
    ground_alt_m: float | None = Field(default=None, ge=-50_000, le=50_000)  # take-off altitude above sea level


def _telemetry_form(v) -> str:
    return "mapping" if isinstance(v, (dict, UserTelemetryConfig)) else "path"


# a tagged union: an error names the mapping's own field (user.telemetry.altitude_m), not both forms
_TelemetryField = Annotated[Union[Annotated[Path, Tag("path")], Annotated[UserTelemetryConfig, Tag("mapping")]],
                            Discriminator(_telemetry_form)]
_UNION_TAGS = {"path", "mapping"}


class UserConfig(_Strict):
    clip: Path
    telemetry: _TelemetryField  # a file, or a file with user-given values
    time_offset_s: float = 0.0
    mount_pitch_deg: float = -90.0  # camera fixed to the airframe when the log has no gimbal
    ground: UserGroundConfig

    @property
    def telemetry_file(self) -> Path:
        return self.telemetry.file if isinstance(self.telemetry, UserTelemetryConfig) else self.telemetry

    @property
    def telemetry_values(self) -> dict:
        """The user-given values (``altitude_m``, ``pitch_deg``, ``ground_alt_m``) that are set."""
        if not isinstance(self.telemetry, UserTelemetryConfig):
            return {}
        return {k: v for k, v in self.telemetry.model_dump(exclude={"file"}).items() if v is not None}


class SceneConfig(_Strict):
    """One scene. ``kind: procedural`` renders its own footage; ``kind: user`` points at a
    real clip with telemetry."""

    name: str = Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.-]+$")

    @field_validator("name")
    @classmethod
    def _no_path(cls, v: str) -> str:
        if v.startswith("."):  # '.', '..' would put the footage folder outside --out
            raise ValueError("a folder name that does not start with '.' (a scene name is no path)")
        return v
    description: str = ""
    kind: Literal["procedural", "user"] = "procedural"
    camera: CameraConfig
    fps: float = Field(default=30.0, gt=0, le=240)
    sequence_length: int = Field(default=120, ge=1)
    n_sequences: int | None = Field(default=None, ge=1)  # procedural: how many to render
    allowed_classes: tuple[str, ...] = ("grass", "path", "plaza", "roof")
    geo: GeoConfig = GeoConfig()
    procedural: ProceduralConfig | None = None
    user: UserConfig | None = None
    # the study protocol place follows (rangebench.protocols); None: the one that claims the scene, else park
    protocol: str | None = None
    _source_path: Path | None = PrivateAttr(default=None)

    @field_validator("protocol")
    @classmethod
    def _known_protocol(cls, v: str | None) -> str | None:
        from rangebench.protocols.catalog import names

        if v is not None and v not in names():
            raise ValueError(f"one of {', '.join(names())}")
        return v

    @model_validator(mode="after")
    def _kind(self):
        if self.kind == "procedural":
            if self.procedural is None:
                raise ValueError("a procedural scene needs a 'procedural' section")
            if self.camera.width_px is None or self.camera.height_px is None:
                raise ValueError("a procedural scene needs camera.width_px and camera.height_px")
        if self.kind == "user" and self.user is None:
            raise ValueError("a user scene needs a 'user' section (clip, telemetry, ground)")
        return self

    @property
    def n_frames(self) -> int | None:
        return None if self.n_sequences is None else self.n_sequences * self.sequence_length

    def digest(self, **extra) -> str:
        """Short content hash of the config plus ``extra`` (the footage cache key)."""
        # the protocol does not change the footage: scenes that name one share its cache
        blob = json.dumps({"cfg": self.model_dump(mode="json", exclude={"protocol"}), **extra}, sort_keys=True,
                          default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:12]


def _loc(loc: tuple) -> str:
    return ".".join(str(p) for p in loc if p not in _UNION_TAGS) or "(top level)"


def _explain(err: dict) -> str:
    got = err.get("input")
    msg = err.get("msg", "invalid")
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        return "unknown field"
    if kind == "missing":
        return "missing (required)"
    msg = msg.removeprefix("Value error, ")
    return f"expected {msg[0].lower() + msg[1:] if msg else 'a valid value'}, got {got!r}"


def scene_config_path(name_or_path: str | Path) -> Path:
    """``park`` -> ``scenes/park.yaml``; a path is taken as is."""
    s = str(name_or_path)
    p = Path(s)
    if p.suffix in (".yaml", ".yml") or "/" in s or p.exists():
        return p
    return SCENES_DIR / f"{s}.yaml"


def load_scene_config(name_or_path: str | Path) -> SceneConfig:
    """Load and validate a scene config by name (``scenes/<name>.yaml``) or path.

    User paths (clip, telemetry, masks, model) are resolved relative to the YAML file.
    Raises ``RangebenchError`` with one line on any problem."""
    path = scene_config_path(name_or_path)
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in SCENES_DIR.glob("*.yaml"))) if SCENES_DIR.is_dir() else ""
        raise file_error(path, f"scene config not found (known scenes: {known or 'none'})")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise file_error(path, f"not valid YAML{where}: {getattr(e, 'problem', e)}") from None
    if not isinstance(data, dict):
        raise file_error(path, f"expected a mapping of scene fields, got {type(data).__name__}")
    data.setdefault("name", path.stem)
    try:
        cfg = SceneConfig.model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        raise file_error(path, f"{_loc(first['loc'])}: {_explain(first)}") from None
    if cfg.user is not None:
        base = path.resolve().parent

        def rel(p):
            return None if p is None else (p if p.is_absolute() else (base / p).resolve())

        g = cfg.user.ground
        ground = g.model_copy(update={"mask_image": rel(g.mask_image), "mask_video": rel(g.mask_video),
                                      "model": rel(g.model)})
        tel = cfg.user.telemetry
        tel = (tel.model_copy(update={"file": rel(tel.file)}) if isinstance(tel, UserTelemetryConfig) else rel(tel))
        cfg = cfg.model_copy(update={"user": cfg.user.model_copy(update={
            "clip": rel(cfg.user.clip), "telemetry": tel, "ground": ground})})
    cfg._source_path = path
    return cfg


def config_source(cfg: SceneConfig) -> Path | None:
    """The YAML file a config was loaded from (None for configs built in code)."""
    return cfg._source_path
