"""Detection probability against range: a logistic psychometric curve fitted per series
(a binomial GLM of detected / visible frames on log slant range), D50 and D90 from it,
and intervals from a character-cluster bootstrap.

The unit of evidence is the character: its frames are correlated, so the frames only
weight the fit, and every interval comes from resampling whole characters (stratified
by sequence where each sequence holds enough of them) and refitting. A range the data
cannot place (the rate never crosses the level, or the resamples leave the interval
open-ended) is reported as None with a one-line reason and the bracket the data do give.

Pure numpy and scipy (expit, the t quantile of the small-sample widening); no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import expit

CI_LEVEL = 0.95
MIN_PER_STRATUM = 5  # stratify by sequence only where every sequence holds at least this many characters
PRIOR_SD_SLOPE = 30.0  # logit per unit of log range: keeps separated data finite, ~flat for real slopes (-5..-25)
PRIOR_SD_INTERCEPT = 30.0
TARGET_HALF_WIDTH_M = 5.0  # the precision `sequences_for_target` projects to
FIT_MODEL = ("logistic: logit p = a + b * (log(range_m) - log(center_m)), binomial on frames, "
             "Gaussian prior sd 30 on a and b")
FIT_MODEL_PX = FIT_MODEL.replace("log(range_m) - log(center_m)", "log(center_px) - log(pixel_height)")


@dataclass(frozen=True)
class Observations:
    """Per-character evidence: ``x`` the stimulus (n,) where detection falls as it grows
    (log slant range, or minus log pixel height), ``k`` successes and ``n`` trials (frames)
    (n,), ``cluster`` (n,) the character each row belongs to (a Resort subject spans
    several sequences), ``stratum`` (n,) its sequence."""

    x: np.ndarray
    k: np.ndarray
    n: np.ndarray
    cluster: np.ndarray
    stratum: np.ndarray

    def __post_init__(self):
        shapes = {len(np.asarray(v)) for v in (self.x, self.k, self.n, self.cluster, self.stratum)}
        if len(shapes) != 1:
            raise ValueError(f"observations must have one length, got {sorted(shapes)}")

    @property
    def n_clusters(self) -> int:
        return len(np.unique(self.cluster))

    @property
    def rate(self) -> np.ndarray:
        return self.k / self.n


def observations(x, k, n, cluster=None, stratum=None) -> tuple[Observations, np.ndarray]:
    """Observations with the rows of zero trials or non-finite stimulus dropped, and the
    mask of the rows kept (n_rows,), to select the same columns of bootstrap weights."""
    x, k, n = (np.asarray(v, float) for v in (x, k, n))
    cluster = np.arange(len(x)) if cluster is None else np.asarray(cluster)
    stratum = np.zeros(len(x), int) if stratum is None else np.asarray(stratum)
    ok = np.isfinite(x) & np.isfinite(k) & np.isfinite(n) & (n > 0)
    return Observations(x[ok], k[ok], n[ok], cluster[ok], stratum[ok]), ok


# ----------------------------------------------------------------------------- the fit

def fit_logistic(obs: Observations, weights: np.ndarray | None = None, center: float | None = None,
                 n_iter: int = 60) -> dict:
    """Penalised maximum-likelihood logistic fit of ``k`` of ``n`` on ``x``, for every row
    of ``weights`` (B, n_obs) at once (how often each observation is drawn; default one
    fit with every observation once). Returns ``{"a": (B,), "b": (B,), "center": float,
    "deviance": (B,)}`` with ``p = sigmoid(a + b * (x - center))``."""
    x, k, n = obs.x, obs.k, obs.n
    w = np.ones((1, len(x))) if weights is None else np.asarray(weights, float)
    c = float(np.mean(x)) if center is None else float(center)
    xc = x - c
    lam = np.array([1.0 / PRIOR_SD_INTERCEPT ** 2, 1.0 / PRIOR_SD_SLOPE ** 2])
    theta = np.zeros((len(w), 2))
    for _ in range(n_iter):
        step = _newton_step(theta, xc, k, n, w, lam)
        theta = theta + step
        if np.abs(step).max() < 1e-9:
            break
    return {"a": theta[:, 0], "b": theta[:, 1], "center": c, "deviance": _deviance(theta, xc, k, n, w)}


def _newton_step(theta, xc, k, n, w, lam) -> np.ndarray:
    """One damped Newton step of the penalised log-likelihood, per replicate: (B, 2)."""
    p = expit(theta[:, :1] + theta[:, 1:] * xc)
    r = w * (k - n * p)
    g = np.stack([r.sum(1), (r * xc).sum(1)], 1) - lam * theta
    v = w * n * p * (1 - p)
    h00, h01, h11 = v.sum(1) + lam[0], (v * xc).sum(1), (v * xc * xc).sum(1) + lam[1]
    det = h00 * h11 - h01 ** 2
    step = np.stack([(h11 * g[:, 0] - h01 * g[:, 1]) / det, (h00 * g[:, 1] - h01 * g[:, 0]) / det], 1)
    big = np.abs(step).max(1, keepdims=True)
    return step * np.minimum(1.0, 5.0 / np.maximum(big, 1e-300))  # at most 5 logit units a step


def _deviance(theta, xc, k, n, w) -> np.ndarray:
    """Binomial deviance of the fit against the saturated model, per replicate."""
    p = np.clip(expit(theta[:, :1] + theta[:, 1:] * xc), 1e-12, 1 - 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(k > 0, k * np.log(k / (n * p)), 0.0)
        t2 = np.where(n - k > 0, (n - k) * np.log((n - k) / (n * (1 - p))), 0.0)
    return 2.0 * (w * (t1 + t2)).sum(1)


def crossing_x(fit: dict, level: float, x_lo: float, x_hi: float) -> np.ndarray:
    """Stimulus where each fitted curve falls through ``level`` (B,), within the data's
    ``[x_lo, x_hi]``; ``+inf`` where the curve is still at or above it at ``x_hi``,
    ``-inf`` where it is already below at ``x_lo``."""
    a, b, c = fit["a"], fit["b"], fit["center"]
    p_at = lambda x: expit(a + b * (x - c))  # noqa: E731
    with np.errstate(divide="ignore", invalid="ignore"):
        x = c + (math.log(level / (1 - level)) - a) / b
    out = np.where(p_at(x_hi) >= level, np.inf, np.where(p_at(x_lo) < level, -np.inf, x))
    return out.astype(float)


# ----------------------------------------------------------------------------- the bootstrap

def cluster_weights(cluster, stratum, rng: np.random.Generator, n_boot: int) -> tuple[np.ndarray, str]:
    """How often each row is drawn in each of ``n_boot`` resamples of whole characters
    (B, n_rows); ``cluster`` (n_rows,) names each row's character, ``stratum`` (n_rows,)
    its sequence. Stratified by sequence when there are several sequences each holding
    >= ``MIN_PER_STRATUM`` characters (fewer per stratum would shrink the spread by
    (m - 1) / m), else over all characters. Returns the weights and the scheme in words."""
    clusters, first, inv = np.unique(np.asarray(cluster), return_index=True, return_inverse=True)
    strat_of = np.asarray(stratum)[first]
    strata, sizes = np.unique(strat_of, return_counts=True)
    stratified = len(strata) > 1 and sizes.min() >= MIN_PER_STRATUM
    groups = [np.nonzero(strat_of == s)[0] for s in strata] if stratified else [np.arange(len(clusters))]
    draws = np.zeros((n_boot, len(clusters)))
    rows = np.arange(n_boot)[:, None]
    for g in groups:
        if len(g):
            np.add.at(draws, (rows, g[rng.integers(0, len(g), size=(n_boot, len(g)))]), 1.0)
    scheme = (f"characters resampled within each of {len(strata)} sequences" if stratified
              else f"{len(clusters)} characters resampled")
    return draws[:, inv.ravel()], scheme


def ci_percentiles(n_clusters: int, level: float = CI_LEVEL) -> tuple[float, float]:
    """Percentiles of the replicates that make the interval: the expanded percentile
    interval (Hesterberg 2015), whose tail area is Phi(sqrt(n/(n-1)) t_{n-1}) so that a
    handful of characters does not give the plain percentile interval's undercoverage."""
    from scipy import stats

    alpha = (1 - level) / 2
    if n_clusters < 2:
        return (alpha * 100, (1 - alpha) * 100)
    z = math.sqrt(n_clusters / (n_clusters - 1)) * stats.t.ppf(1 - alpha, n_clusters - 1)
    tail = float(stats.norm.sf(z))
    return (tail * 100, (1 - tail) * 100)


def wilson_interval(p_hat: float, n: int, level: float = CI_LEVEL) -> tuple[float, float]:
    """Wilson score interval of a proportion ``p_hat`` over ``n`` independent trials."""
    from scipy import stats

    z = float(stats.norm.ppf(1 - (1 - level) / 2))
    centre = (p_hat + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p_hat * (1 - p_hat) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def interval_of(values: np.ndarray, n_clusters: int) -> list[float]:
    """The interval of replicate values (+-inf allowed: an infinite end means the data leave
    it open); NaN replicates are dropped, all-NaN gives [nan, nan]."""
    v = np.asarray(values, float)
    v = v[~np.isnan(v)]
    if not len(v):
        return [math.nan, math.nan]
    lo, hi = np.percentile(v, ci_percentiles(n_clusters), method="inverted_cdf")
    return [float(lo), float(hi)]


# ----------------------------------------------------------------------------- a range

def bracket(obs: Observations, level: float) -> tuple[float, float]:
    """The stimulus bracket the raw characters give for the fall through ``level``: between
    the furthest character at or above it and the nearest one below (in that order when
    the data fall monotonically; the span where they mix otherwise). NaN ends where no
    character is on that side."""
    above, below = obs.x[obs.rate >= level], obs.x[obs.rate < level]
    last_above = float(above.max()) if len(above) else math.nan
    first_below = float(below.min()) if len(below) else math.nan
    if math.isnan(last_above) or math.isnan(first_below):
        return (last_above, first_below)
    return (min(last_above, first_below), max(last_above, first_below))


@dataclass(frozen=True)
class CurveFit:
    """A series' fitted curve (``fit``) and its bootstrap refits (``boot``, None when no
    level can be crossed), made once and read for every level, the band and the summary."""

    obs: Observations
    fit: dict | None
    boot: dict | None
    scheme: str

    @classmethod
    def of(cls, obs: Observations, weights: np.ndarray, scheme: str) -> "CurveFit":
        """``weights`` (B, n_obs): the character resamples (``cluster_weights``, kept columns)."""
        if not len(obs.x):
            return cls(obs, None, None, scheme)
        fit = fit_logistic(obs)
        boot = fit_logistic(obs, weights, center=fit["center"]) if len(weights) else None
        return cls(obs, fit, boot, scheme)

    def ranges(self, levels: dict[str, float], to_m, unit: str = "m", what: str = "the rate",
               ends: tuple[str, str] = ("nearest", "furthest")) -> dict[str, dict]:
        """Where the curve falls through each of ``levels`` (name -> level), with its
        interval, or None with the reason; ``to_m`` maps the stimulus to the reported unit
        (``np.exp`` for log range). Each: ``{"value", "ci", "note", "bracket", "fraction_open"}``."""
        if self.fit is None:
            return {name: _unplaced("no characters", [None, None]) for name in levels}
        return {name: place_range(self.obs, lv, self.fit, self.boot, to_m, unit, what, ends)
                for name, lv in levels.items()}

    def crossings(self, level: float) -> tuple[float, np.ndarray]:
        """The stimulus where the curve falls through ``level`` and the same in every refit
        (B,), with +-inf where it does not within the data (``crossing_x``)."""
        x_lo, x_hi = float(self.obs.x.min()), float(self.obs.x.max())
        boot = crossing_x(self.boot, level, x_lo, x_hi) if self.boot is not None else np.full(1, np.nan)
        return float(crossing_x(self.fit, level, x_lo, x_hi)[0]), boot

    def band(self, x_grid: np.ndarray) -> dict | None:
        """The fitted curve on ``x_grid`` (g,) with its pointwise 95% band from the refits:
        ``{"p", "lo", "hi"}`` each (g,); None without refits."""
        if self.fit is None or self.boot is None:
            return None
        lo, hi = np.percentile(_sigmoid_on(self.boot, x_grid), ci_percentiles(self.obs.n_clusters), axis=0)
        return {"p": _sigmoid_on(self.fit, x_grid)[0], "lo": lo, "hi": hi}

    def summary(self, center_unit: str = "m", to_m=np.exp, model: str = FIT_MODEL) -> dict:
        """The ``fit`` block: model, parameters, characters, frames, deviance, bootstrap."""
        o = self.obs
        if self.fit is None:
            return {"model": model, "n_characters": 0, "n_rows": 0, "n_frames": 0, "bootstrap": self.scheme}
        f = self.fit
        return {"model": model, "a": float(f["a"][0]), "b_per_log_unit": float(f["b"][0]),
                f"center_{center_unit}": float(to_m(f["center"])), "n_characters": o.n_clusters,
                "n_rows": int(len(o.x)), "n_frames": int(o.n.sum()), "n_successes": int(round(o.k.sum())),
                "deviance": float(f["deviance"][0]), "df": int(len(o.x) - 2), "bootstrap": self.scheme}


def _sigmoid_on(fit: dict, x_grid: np.ndarray) -> np.ndarray:
    """Each fit's p on ``x_grid``: (B, g)."""
    return expit(fit["a"][:, None] + fit["b"][:, None] * (np.asarray(x_grid)[None] - fit["center"]))


def place_range(obs: Observations, level: float, fit: dict, boot: dict | None, to_m, unit: str = "m",
                what: str = "the rate", ends: tuple[str, str] = ("nearest", "furthest")) -> dict:
    """One level of ``CurveFit.ranges`` from the full-data ``fit`` and the bootstrap
    refits ``boot``; ``ends`` names the characters at the low and high stimulus."""
    x_lo, x_hi = float(obs.x.min()), float(obs.x.max())
    br = bracket(obs, level)
    br_out = sorted(float(to_m(v)) for v in br) if not any(map(math.isnan, br)) else None
    if math.isnan(br[1]):
        return _unplaced(f"{what} stays at or above {level:g} out to the {ends[1]} character, at "
                         f"{_fmt(to_m(x_hi), unit)}: beyond it", [float(to_m(x_hi)), None])
    if math.isnan(br[0]):
        return _unplaced(f"{what} is below {level:g} already at the {ends[0]} character, at "
                         f"{_fmt(to_m(x_lo), unit)}: before it", [None, float(to_m(x_lo))])
    point = float(crossing_x(fit, level, x_lo, x_hi)[0])
    cross = crossing_x(boot, level, x_lo, x_hi) if boot is not None else np.full(1, np.nan)
    lo, hi = interval_of(cross, obs.n_clusters)
    open_frac = float(np.mean(~np.isfinite(cross)))
    if not (math.isfinite(point) and math.isfinite(lo) and math.isfinite(hi)):
        return _unplaced(f"{obs.n_clusters} characters cannot place it: in {open_frac:.0%} of the character "
                         f"resamples {what} does not fall through {level:g} within the data; the characters put it "
                         f"between {_fmt(br_out[0], unit)} and {_fmt(br_out[1], unit)} "
                         f"({_side_text(obs, br, level)})", br_out, open_frac)
    return {"value": float(to_m(point)), "ci": sorted([float(to_m(lo)), float(to_m(hi))]), "note": None,
            "bracket": br_out, "fraction_open": open_frac}


def _side_text(obs: Observations, br, level: float) -> str:
    between = int(((obs.x > br[0]) & (obs.x < br[1])).sum())
    if between:
        return f"{between} characters between them mix rates above and below {level:g}"
    return f"the last at or above {level:g}, then the first below, with no character between them"


def _unplaced(note: str, br, open_frac: float | None = None) -> dict:
    return {"value": None, "ci": [None, None], "note": note, "bracket": br, "fraction_open": open_frac}


def _fmt(v: float, unit: str) -> str:
    return f"{v:.1f} {unit}" if unit == "m" else f"{v:.0f} {unit}"


def sequences_for_target(ci: list, n_clusters: int, n_sequences: int,
                         half_width_m: float = TARGET_HALF_WIDTH_M) -> int | None:
    """Sequences (in all) that would bring the interval to +-``half_width_m``, extrapolating
    its half-width as 1/sqrt(characters) at this run's characters per sequence; None when
    the interval is not placed."""
    if ci[0] is None or n_clusters < 1 or n_sequences < 1:
        return None
    half = (ci[1] - ci[0]) / 2.0
    need_chars = n_clusters * (half / half_width_m) ** 2
    return max(n_sequences, int(math.ceil(need_chars / (n_clusters / n_sequences))))


def crossing_difference(fit_a: CurveFit, fit_b: CurveFit, level: float = 0.5) -> dict:
    """Where ``fit_b``'s curve falls through ``level`` minus where ``fit_a``'s does, in
    metres (both fitted on log range), with its interval over the refits: row i of one
    pairs with row i of the other, so give both the same resamples when they hold the same
    characters (paired) and independent ones otherwise. ``{"diff_m", "diff_ci_m",
    "note"}``; ``diff_m`` None with the note when either crossing or the interval is open."""
    (pa, ba), (pb, bb) = fit_a.crossings(level), fit_b.crossings(level)
    with np.errstate(invalid="ignore"):
        diff = np.exp(bb) - np.exp(ba)
    n = min(fit_a.obs.n_clusters, fit_b.obs.n_clusters)
    lo, hi = interval_of(np.where(np.isnan(diff), np.inf, diff), n)
    if not all(map(math.isfinite, (pa, pb, lo, hi))):
        return {"diff_m": None, "diff_ci_m": [None, None],
                "note": f"in {np.mean(~np.isfinite(diff)):.0%} of the resamples a crossing does not fall within the "
                        "data, so the interval is open"}
    return {"diff_m": float(math.exp(pb) - math.exp(pa)), "diff_ci_m": [float(lo), float(hi)], "note": None}

